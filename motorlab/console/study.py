"""The study dashboard (``motorlab monitor STUDY``): every session of a study, read-only.

Everything comes from the study's files, read again on every request (a manifest is read only
when it changed): sessions in progress on this machine, or on another one writing to a shared
folder, show their new trials as their manifests change.  No live loop is needed.

Paths never leave the study.  A URL names a participant, a session and a trial file; each is
looked up among what the scan found (the sessions' folders, the files their manifests list),
never joined onto a path as given; a listed name must be a plain file name, and every folder and
file on the way is refused when it is a symbolic link or resolves outside the study.
"""

from __future__ import annotations

import math
import os
import re
import stat
import threading
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from motorlab.console.web import static_text

#: A session's manifest, and the folders a scan looks in.
MANIFEST = "session.json"
#: A trial file name a manifest may list (a plain name in the session's folder).
TRIAL_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,200}\.mcap")
#: Points per trace a trial's drill-down is sent at most (evenly decimated).
TRACE_POINTS = 2000
#: A session "in progress" whose manifest has not changed for this long is called quiet, s.
QUIET_S = 300.0


class StudyView:
    """What the dashboard reads from one study folder.

    Parameters
    ----------
    study : Path
        The study folder.
    task_of : callable
        ``task_of(manifest)``: the session's task (its ``planned_trials`` and
        ``trial_result``), or raises for one that is not installed.
    """

    def __init__(self, study: Path, task_of: Callable[[dict], object]) -> None:
        self.root = Path(study).resolve()
        self.task_of = task_of
        self._manifests: dict[Path, tuple[tuple, dict | None, str | None]] = {}
        self._results: dict[tuple, dict] = {}
        self._lock = threading.Lock()

    # -- the scan --------------------------------------------------------------------------

    def _inside(self, path: Path) -> bool:
        """``path`` is no symbolic link and resolves inside the study."""
        try:
            if stat.S_ISLNK(os.lstat(path).st_mode):
                return False
            return path.resolve().is_relative_to(self.root)
        except OSError:
            return False

    def _folders(self, parent: Path, prefix: str) -> list[Path]:
        try:
            entries = sorted(os.scandir(parent), key=lambda e: e.name)
        except OSError:
            return []
        return [Path(e.path) for e in entries if e.name.startswith(prefix)
                and e.is_dir(follow_symlinks=False)]  # fmt: skip

    def _manifest(self, path: Path) -> tuple[dict | None, str | None]:
        """The manifest at ``path`` (cached while its size and time stay), or its problem."""
        from motorlab.errors import MotorlabError
        from motorlab.recording import read_manifest

        try:
            info = os.stat(path, follow_symlinks=False)
        except OSError as exc:
            return None, f"manifest: {exc.strerror}"
        key = (info.st_mtime_ns, info.st_size)
        with self._lock:
            cached = self._manifests.get(path)
        if cached is not None and cached[0] == key:
            return cached[1], cached[2]
        if not self._inside(path):
            found = (None, "manifest: a link or outside the study; not read")
        else:
            try:
                found = (read_manifest(path), None)
            except MotorlabError as exc:
                found = (None, f"manifest: {exc}")
        with self._lock:
            self._manifests[path] = (key, *found)
        return found

    def sessions(self) -> list[dict]:
        """One row per session: participant, session, status, trials recorded and expected,
        problems, last activity (UTC text), and whether it was set aside."""
        rows = []
        for sub in self._folders(self.root, "sub-"):
            places = [(ses, False) for ses in self._folders(sub, "ses-")]
            places += [(ses, True) for ses in self._folders(sub / ".replaced", "ses-")]
            for folder, aside in places:
                rows.append(self._row(sub, folder, aside))
        return rows

    def _row(self, sub: Path, folder: Path, aside: bool) -> dict:
        manifest, problem = self._manifest(folder / MANIFEST)
        row = {"participant": sub.name[4:], "session": folder.name[4:], "key": _key(sub, folder),
               "set_aside": aside, "status": "set aside" if aside else "unknown",
               "recorded": 0, "expected": None, "problems": [problem] if problem else [],
               "last_activity_utc": None, "task": None}  # fmt: skip
        if manifest is None:
            return row
        trials = manifest.get("trials") if isinstance(manifest.get("trials"), list) else []
        events = manifest.get("events") if isinstance(manifest.get("events"), list) else []
        row["recorded"] = len(trials)
        row["task"] = manifest.get("task") if isinstance(manifest.get("task"), str) else None
        try:
            row["expected"] = self.task_of(manifest).planned_trials(manifest)
        except Exception as exc:
            row["problems"].append(f"task: {exc}")
        status = manifest.get("status")
        updated = _utc(manifest.get("updated_utc"))
        row["last_activity_utc"] = manifest.get("updated_utc") if updated else None
        if not aside:
            row["status"] = {"in_progress": "in progress", "complete": "complete",
                             "aborted": "interrupted", "interrupted": "interrupted"
                             }.get(status, str(status))  # fmt: skip
            if status == "in_progress" and updated is not None:
                quiet = (datetime.now(UTC) - updated).total_seconds()
                if quiet > QUIET_S:
                    row["status"] = f"in progress (quiet for {quiet / 60:.0f} min)"
        dropped = sum(1 for e in events if isinstance(e, dict) and e.get("type") == "trial_dropped")
        if dropped:
            row["problems"].append(f"{dropped} trial(s) dropped")
        missing = [t.get("file") for t in trials if isinstance(t, dict)
                   and not (folder / str(t.get("file"))).is_file()]  # fmt: skip
        if missing:
            row["problems"].append(f"{len(missing)} listed file(s) missing")
        return row

    # -- one session, one trial -----------------------------------------------------------------

    def _session(self, key: str) -> tuple[Path, dict] | None:
        """The session folder and manifest of ``key`` (one of the scan's keys), else None."""
        for sub in self._folders(self.root, "sub-"):
            for parent in (sub, sub / ".replaced"):
                for folder in self._folders(parent, "ses-"):
                    if _key(sub, folder) == key and self._inside(folder):
                        manifest, _ = self._manifest(folder / MANIFEST)
                        return (folder, manifest) if manifest is not None else None
        return None

    def trials(self, key: str) -> list[dict] | None:
        """A session's trials: run, kind, systems, file, ticks, and the task's results; None
        for a session the study does not have."""
        found = self._session(key)
        if found is None:
            return None
        folder, manifest = found
        rows = []
        for entry in manifest.get("trials") or []:
            if not isinstance(entry, dict):
                continue
            name = str(entry.get("file", ""))
            kind = entry.get("kind") or entry.get("phase")
            row = {"run": entry.get("run"), "kind": kind, "file": name,
                   "systems": entry.get("systems") or entry.get("rendered"),
                   "ticks": entry.get("ticks"), "result": {}, "problem": None}  # fmt: skip
            path = self._trial_path(folder, manifest, name)
            if path is None:
                row["problem"] = "not a file of this session"
            else:
                row["result"], row["problem"] = self._result(manifest, path)
            rows.append(row)
        return rows

    def _trial_path(self, folder: Path, manifest: dict, name: str) -> Path | None:
        listed = {str(t.get("file")) for t in manifest.get("trials") or [] if isinstance(t, dict)}
        if name not in listed or not TRIAL_NAME.fullmatch(name):
            return None
        path = folder / name
        return path if self._inside(path) and path.is_file() else None

    def _result(self, manifest: dict, path: Path) -> tuple[dict, str | None]:
        from motorlab.errors import MotorlabError
        from motorlab.recording import read_trial

        info = path.stat()
        key = (str(path), info.st_mtime_ns, info.st_size)
        with self._lock:
            if key in self._results:
                return self._results[key], None
        try:
            result = self.task_of(manifest).trial_result(read_trial(path))
        except (MotorlabError, OSError, KeyError, TypeError, ValueError) as exc:
            return {}, f"{type(exc).__name__}: {exc}"
        with self._lock:
            self._results[key] = result
        return result, None

    def trace(self, key: str, name: str) -> dict | None:
        """One trial's samples, every float field evenly decimated to :data:`TRACE_POINTS`
        points; None for a trial the session does not list."""
        from motorlab.recording import read_trial

        found = self._session(key)
        if found is None:
            return None
        folder, manifest = found
        path = self._trial_path(folder, manifest, name)
        if path is None:
            return None
        samples = read_trial(path).samples
        step = max(1, math.ceil(len(samples) / TRACE_POINTS))
        picked = samples[::step]
        fields = [n for n in samples.dtype.names if samples.dtype[n].kind == "f" and n != "t_s"]
        t = picked["t_s"] if "t_s" in samples.dtype.names else np.arange(len(picked)) * step
        return {"file": name, "ticks": len(samples), "step": step, "t_s": t.tolist(),
                "fields": {n: picked[n].tolist() for n in fields}}  # fmt: skip

    # -- the application -------------------------------------------------------------------

    def app(self):
        """The dashboard's starlette application (GET only)."""
        from starlette.applications import Starlette
        from starlette.responses import HTMLResponse, JSONResponse, Response
        from starlette.routing import Route

        from motorlab.console.hub import plain
        from motorlab.console.live import no_icon, static_routes

        page = static_text("study.html")

        async def index(request):
            return HTMLResponse(page)

        async def sessions(request):
            return JSONResponse(plain({"study": self.root.name, "sessions": self.sessions()}))

        async def trials(request):
            rows = self.trials(request.path_params["key"])
            if rows is None:
                return Response("no such session\n", status_code=404, media_type="text/plain")
            return JSONResponse(plain({"trials": rows}))

        async def trace(request):
            found = self.trace(request.path_params["key"], request.path_params["name"])
            if found is None:
                return Response("no such trial\n", status_code=404, media_type="text/plain")
            return JSONResponse(plain(found))

        return Starlette(routes=[
            Route("/", index), Route("/favicon.ico", no_icon),
            Route("/api/sessions", sessions), Route("/api/session/{key}", trials),
            Route("/api/session/{key}/{name}", trace),
            *static_routes(("plot.js", "study.js", "console.css")),
        ])  # fmt: skip


def _key(sub: Path, folder: Path) -> str:
    """A session's name in URLs: ``<participant>~<session>``, with ``~aside`` for a set-aside
    one (ids are letters, digits and dashes, so ``~`` never occurs in them)."""
    aside = "~aside" if folder.parent.name == ".replaced" else ""
    return f"{sub.name[4:]}~{folder.name[4:]}{aside}"


def _utc(text) -> datetime | None:
    if not isinstance(text, str):
        return None
    try:
        stamp = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        return None
    return stamp if stamp.tzinfo else stamp.replace(tzinfo=UTC)


def open_study_dashboard(study: Path, task_of, *, port: int):
    """The dashboard of ``study`` and its server on 127.0.0.1:``port`` (bound, not serving).

    Raises
    ------
    UsageError
        ``study`` is not a folder, or the port cannot be bound.
    """
    from motorlab.console.web import ServerThread
    from motorlab.errors import UsageError

    if not Path(study).is_dir():
        raise UsageError(f"{study}: expected a study folder, found none")
    view = StudyView(study, task_of)
    return view, ServerThread(view.app(), "127.0.0.1", port, flag="--port")
