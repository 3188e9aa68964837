"""Find what a study folder holds: sessions, their manifests, the trials to analyse.

:func:`scan_study` reads only the manifests (``session.json``) and the folder listing; the
trial files are read later, in parallel, by :mod:`motorlab.analysis.batch`. It checks that the
folder is a study, that it is not empty and that every manifest names the same protocol
version and the same task, and writes down (rather than raising) anything wrong with a single
session or file.  It is the one scanner of every task: the task a study belongs to is the
``task`` its manifests name (:func:`study_task`; the caller resolves the name through the
task registry, which this room does not import).

Only regular files inside the study folder become trials: a FIFO, a device node, a folder or a
socket with a trial file's name is listed as a problem and never opened (a FIFO would block
the reader forever, ``/dev/zero`` never ends), and so is a file reached through a symbolic
link that leaves the study folder, unless ``follow_links`` allows it.
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass, field
from pathlib import Path

from motorlab._util import describe_file_type
from motorlab.errors import AnalysisError, RecordingError
from motorlab.recording import StudyLayout, parse_trial_name, read_manifest

#: A session.json larger than this is not read (a full manifest of 9999 trials is ~5 MB).
MAX_MANIFEST_BYTES = 64 << 20

__all__ = ["SessionInfo", "StudyScan", "TrialTask", "scan_study", "study_task"]


@dataclass(frozen=True)
class TrialTask:
    """One trial to analyse: what its name and its manifest entry say about it.

    ``expected_sha256`` is None for a file no manifest lists; ``systems``, ``block`` and
    ``position`` come from the manifest entry (the file's own metadata takes over once read).
    """

    index: int
    participant: str
    seating: str
    run: int
    kind: str
    path: str
    file: str
    expected_sha256: str | None
    systems: tuple[str, ...] = ()
    block: int | None = None
    position: int | None = None
    recorded_frequency_hz: float | None = None
    recorded_verdict: str | None = None
    listed: bool = True


@dataclass(frozen=True)
class SessionInfo:
    """A ``sub-<id>/ses-<seating>`` folder and what its manifest says (None if unreadable)."""

    participant: str
    seating: str
    path: str
    manifest: dict | None


@dataclass
class StudyScan:
    """The result of :func:`scan_study`.

    Attributes
    ----------
    root : Path
    protocol_name, protocol_sha256 : str or None
        From the manifests (None when no manifest could be read).
    sessions : list of SessionInfo
        Sorted by participant, seating.
    tasks : list of TrialTask
        Sorted by participant, seating, run, kind; ``index`` is the position in this list.
    problems : list of dict
        ``{"file", "problem", "stage", "participant", "seating", "run"}`` rows.
    task : object
        The task the readable manifests name (``default`` where a manifest names none, see
        :func:`study_task`).
    """

    root: Path
    protocol_name: str | None
    protocol_sha256: str | None
    sessions: list[SessionInfo]
    tasks: list[TrialTask]
    problems: list[dict] = field(default_factory=list)
    task: object = None


def _rel(root: Path, path: Path) -> str:
    try:
        return path.relative_to(root).as_posix()
    except ValueError:
        return str(path)


@dataclass(frozen=True)
class _Folder:
    """Where a session folder really is, and whether that is inside the study folder."""

    real: Path
    inside: bool

    @classmethod
    def of(cls, path: Path, root_real: Path) -> _Folder:
        real = Path(os.path.realpath(path))
        return cls(real, real.is_relative_to(root_real))


def _refusal(
    path: Path, root_real: Path, *, follow_links: bool, folder: _Folder | None = None
) -> str | None:
    """Why ``path`` must not be opened, or None for a regular file the scan may pass on.

    Missing paths return None (the caller reports them as missing).  Checked with
    ``os.lstat`` / ``os.stat`` only: nothing is opened here.  ``folder``: the path's folder
    (:meth:`_Folder.of`), so that a file that is not a link costs one ``lstat`` instead of
    one for each part of its path (a study of 15,000 trials scanned in a second otherwise).
    """
    try:
        own = os.lstat(path)
    except FileNotFoundError:
        return None
    except OSError as exc:
        return f"cannot be examined ({exc.strerror or exc}); not read"
    if folder is not None and stat.S_ISREG(own.st_mode):
        # Not a link: the file really is where its folder really is.
        if follow_links or folder.inside:
            return None
        real = folder.real / path.name
    else:
        try:
            target = os.stat(path)
        except OSError:
            return "is a broken symbolic link; not read"
        if not stat.S_ISREG(target.st_mode):
            return f"is {describe_file_type(target.st_mode)}, not a regular file; never opened"
        real = Path(os.path.realpath(path))
    if not follow_links and not real.is_relative_to(root_real):
        how = "is a symbolic link" if stat.S_ISLNK(own.st_mode) else "sits in a linked folder"
        return (
            f"{how} leading outside the study folder (to {real}); not read (follow_links allows it)"
        )
    return None


def _int_or_none(value) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def _float_or_none(value) -> float | None:
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    return None


def _str_or_none(value) -> str | None:
    return value if isinstance(value, str) else None


def _problem(file: str, problem: str, *, participant=None, seating=None, run=None) -> dict:
    return {
        "file": file,
        "problem": problem,
        "stage": "scan",
        "participant": participant,
        "seating": seating,
        "run": run,
    }


def scan_study(
    root: str | Path, *, follow_links: bool = False, default_task: str | None = None
) -> StudyScan:
    """List a study's sessions and trials from its manifests and folders.

    Parameters
    ----------
    root : path-like
        The study folder (``STUDY/participants.tsv``, ``STUDY/sub-<id>/ses-<seating>/``).
    follow_links : bool, keyword-only
        Read trial files and manifests reached through symbolic links that leave the study
        folder.  By default they are listed in ``problems`` and not read.  Links inside the
        study folder are always followed; a path that is not a regular file (FIFO, device,
        folder) is never opened either way.
    default_task : str, optional
        The task of a manifest that names none (written before manifests named their task).

    Returns
    -------
    StudyScan
        Every trial a manifest lists (present or not) and every trial file found that no
        manifest lists. Problems found here (an unreadable manifest, a listed file that is
        missing, an unlisted file) are in ``problems``; the trials stay in ``tasks`` so that
        the batch reports them per trial.  Paths that must not be opened (see
        ``follow_links``) are in ``problems`` only.

    Raises
    ------
    AnalysisError
        The folder does not exist, is not a study (no ``sub-*/ses-*`` folders and no
        ``participants.tsv``), is an empty study (no trials at all), or its manifests name
        more than one protocol version (different SHA-256) or more than one task.
    """
    root = Path(root)
    if not root.is_dir():
        raise AnalysisError(f"{root}: expected a study folder, found {_what(root)}")
    root_real = Path(os.path.realpath(root))
    layout = StudyLayout(root)
    refs = layout.find_sessions()
    if not refs:
        if layout.participants_path.exists():
            raise AnalysisError(
                f"{root}: empty study: participants.tsv but no sub-<id>/ses-<seating> folders"
            )
        raise AnalysisError(
            f"{root}: not a motorlab study: expected participants.tsv and "
            "sub-<id>/ses-<seating> folders, found neither"
        )
    problems: list[dict] = []
    sessions: list[SessionInfo] = []
    raw_tasks: list[dict] = []
    by_sha: dict[str, list[str]] = {}
    names: set[str] = set()
    by_task: dict[object, list[str]] = {}
    for ref in refs:
        where = _rel(root, ref.manifest_path)
        manifest = _scan_manifest(ref, where, root_real, problems, follow_links=follow_links)
        if manifest is not None:
            _note_task(by_task, manifest, ref, default_task)
            proto = manifest.get("protocol")
            proto = proto if isinstance(proto, dict) else {}
            sha = proto.get("sha256")
            if isinstance(sha, str):
                by_sha.setdefault(sha, []).append(f"sub-{ref.participant}/ses-{ref.seating}")
                names.add(str(proto.get("name")))
        sessions.append(SessionInfo(ref.participant, ref.seating, str(ref.path), manifest))
        listed: set[str] = set()
        folder = _Folder.of(ref.path, root_real)
        # Each trial's path in the study, as _rel gives it, without pathlib for each of them.
        rel_folder = _rel(root, ref.path)
        entries = (manifest or {}).get("trials") or []
        if not isinstance(entries, list):
            problems.append(
                _problem(
                    where,
                    f"manifest 'trials' is {type(entries).__name__}, not a list; ignored",
                    participant=ref.participant,
                    seating=ref.seating,
                )
            )
            entries = []
        for entry in entries:
            name = entry.get("file") if isinstance(entry, dict) else None
            parsed = parse_trial_name(name) if isinstance(name, str) else None
            if parsed is None or parsed[:2] != (ref.participant, ref.seating):
                problems.append(
                    _problem(
                        where,
                        f"manifest entry {entry!r:.80} does not name a trial file of this "
                        "session; ignored",
                        participant=ref.participant,
                        seating=ref.seating,
                    )
                )
                continue
            listed.add(name)
            path = ref.path / name
            rel = f"{rel_folder}/{name}"
            refusal = _refusal(path, root_real, follow_links=follow_links, folder=folder)
            if refusal is not None:
                problems.append(
                    _problem(
                        rel,
                        refusal,
                        participant=ref.participant,
                        seating=ref.seating,
                        run=parsed[2],
                    )
                )
                continue
            if not os.path.isfile(path):
                problems.append(
                    _problem(
                        rel,
                        "missing: listed in session.json but not in the session folder",
                        participant=ref.participant,
                        seating=ref.seating,
                        run=parsed[2],
                    )
                )
            systems = entry.get("systems")
            raw_tasks.append(
                {
                    "participant": ref.participant,
                    "seating": ref.seating,
                    "run": parsed[2],
                    "kind": parsed[3],
                    "path": str(path),
                    "file": rel,
                    "expected_sha256": _str_or_none(entry.get("sha256")),
                    "systems": tuple(str(s) for s in systems) if isinstance(systems, list) else (),
                    "block": _int_or_none(entry.get("block")),
                    "position": _int_or_none(entry.get("position")),
                    "recorded_frequency_hz": _float_or_none(entry.get("frequency_hz")),
                    "recorded_verdict": _str_or_none(entry.get("verdict")),
                }
            )
        for name in sorted(os.listdir(ref.path)):  # the order of sorted(iterdir())
            if name in listed:
                continue
            parsed = parse_trial_name(name)
            if parsed is None or parsed[:2] != (ref.participant, ref.seating):
                continue
            path = ref.path / name
            rel = f"{rel_folder}/{name}"
            refusal = _refusal(path, root_real, follow_links=follow_links, folder=folder)
            if refusal is not None:
                problems.append(
                    _problem(
                        rel,
                        refusal,
                        participant=ref.participant,
                        seating=ref.seating,
                        run=parsed[2],
                    )
                )
                continue
            if manifest is not None:
                problems.append(
                    _problem(
                        rel,
                        "not listed in session.json (written just before a crash?); analysed "
                        "from its own metadata, checksum unchecked",
                        participant=ref.participant,
                        seating=ref.seating,
                        run=parsed[2],
                    )
                )
            raw_tasks.append(
                {
                    "participant": parsed[0],
                    "seating": parsed[1],
                    "run": parsed[2],
                    "kind": parsed[3],
                    "path": str(path),
                    "file": rel,
                    "expected_sha256": None,
                    "listed": False,
                }
            )
    task = _one_task(root, by_task)
    if len(by_sha) > 1:
        detail = "; ".join(
            f"{sha[:12]}: {', '.join(where[:3])}{' ...' if len(where) > 3 else ''}"
            for sha, where in sorted(by_sha.items())
        )
        raise AnalysisError(
            f"{root}: the sessions were recorded under {len(by_sha)} versions of protocol "
            f"{'/'.join(sorted(names))} (SHA-256 {detail}); analyse each version separately"
        )
    if not raw_tasks:
        raise AnalysisError(
            f"{root}: empty study: {len(sessions)} session folder(s) but no trials in them"
        )
    raw_tasks.sort(key=lambda t: (t["participant"], t["seating"], t["run"], t["kind"], t["file"]))
    tasks = [TrialTask(index=i, **t) for i, t in enumerate(raw_tasks)]
    sha = next(iter(by_sha)) if by_sha else None
    name = next(iter(names)) if len(names) == 1 else None
    return StudyScan(root, name, sha, sessions, tasks, problems, task)


def study_task(
    root: str | Path, *, follow_links: bool = False, default_task: str | None = None
) -> object:
    """The task a study's manifests name: what :attr:`StudyScan.task` will be, from the
    manifests alone (read with :func:`scan_study`'s rules: a manifest reached through a link
    leaving the study is not read unless ``follow_links``; an unreadable one names nothing).

    Returns
    -------
    object
        The ``task`` of the readable manifests as written (``default_task`` for a manifest
        that names none); ``default_task`` when no manifest can be read.  The caller resolves
        it through the task registry, which refuses a name it does not know.

    Raises
    ------
    AnalysisError
        The folder is not a study (as :func:`scan_study`), or its manifests name more than
        one task.
    """
    root = Path(root)
    if not root.is_dir():
        raise AnalysisError(f"{root}: expected a study folder, found {_what(root)}")
    root_real = Path(os.path.realpath(root))
    by_task: dict[object, list[str]] = {}
    for ref in StudyLayout(root).find_sessions():
        manifest = _scan_manifest(
            ref, _rel(root, ref.manifest_path), root_real, [], follow_links=follow_links
        )
        if manifest is not None:
            _note_task(by_task, manifest, ref, default_task)
    return _one_task(root, by_task) if by_task else default_task


def _note_task(by_task: dict, manifest: dict, ref, default_task: str | None) -> None:
    task = manifest.get("task", default_task)
    key = task if isinstance(task, str) or task is None else repr(task)[:40]
    by_task.setdefault(key, []).append(f"sub-{ref.participant}/ses-{ref.seating}")


def _one_task(root: Path, by_task: dict[object, list[str]]) -> object:
    """The one task of ``by_task`` (task -> sessions); mixed tasks are refused in one line."""
    if len(by_task) <= 1:
        return next(iter(by_task), None)
    detail = " and ".join(
        f"{'no task named' if task is None else f'{task:.40}'} "
        f"({', '.join(where[:3])}{' ...' if len(where) > 3 else ''})"
        for task, where in sorted(by_task.items(), key=lambda kv: str(kv[0]))
    )
    raise AnalysisError(
        f"{root}: mixed tasks: the sessions are of {len(by_task)} tasks, {detail}; "
        "analyse each task's sessions separately"
    )


def _scan_manifest(
    ref, where: str, root_real: Path, problems: list[dict], *, follow_links: bool
) -> dict | None:
    """The session's manifest, or None (with a problem row) when it cannot be used."""

    def note(problem: str) -> None:
        problems.append(_problem(where, problem, participant=ref.participant, seating=ref.seating))

    unchecked = "its trial files are analysed from their own metadata, unchecked"
    path = ref.manifest_path
    if not os.path.lexists(path):
        if any(ref.path.iterdir()):
            note(
                "no session.json; the session's trial files are analysed from their own "
                "metadata, unchecked"
            )
        return None
    refusal = _refusal(path, root_real, follow_links=follow_links)
    if refusal is None and path.stat().st_size > MAX_MANIFEST_BYTES:
        refusal = f"is {path.stat().st_size} bytes, more than a manifest can be; not read"
    if refusal is not None:
        note(f"session manifest {refusal}; {unchecked}")
        return None
    try:
        return read_manifest(path)
    except (RecordingError, ValueError, RecursionError) as exc:
        note(f"session manifest unreadable ({_tail(exc)}); {unchecked}")
        return None


def _what(path: Path) -> str:
    if not path.exists():
        return "nothing there"
    return "a file" if path.is_file() else "something that is not a folder"


def _tail(exc: Exception) -> str:
    """The message of a recording error without its leading path (the row names the file)."""
    text = str(exc)
    head, sep, rest = text.partition(": ")
    return rest if sep and ("/" in head or head.endswith(".json")) else text
