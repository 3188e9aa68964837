"""The output folder of an export: checked, staged beside its final place, published by a
rename, and marked.

The export is written into a temporary folder beside ``out`` and renamed into place once it is
complete, so that a crash, a full disk or Ctrl-C leaves nothing under ``out`` that looks like
an export.  A marker file (:data:`MARKER_NAME`) lists what the export wrote; ``force``
replaces only a folder holding such a marker and nothing else.
"""

from __future__ import annotations

import errno
import json
import os
import secrets
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from motorlab._util import read_regular_file
from motorlab.errors import ExportError, MotorlabError
from motorlab.recording import StudyLayout, parse_trial_name
from motorlab.recording.atomic import fsync_dir

#: The file every export writes at its root: what wrote it and every file it wrote.  ``force``
#: replaces a folder only if this file says the folder holds an export and nothing else.
MARKER_NAME = ".motorlab-export.json"
MARKER_FORMAT = "motorlab-export/1"
#: The marker lists every file of an export (a few per trial).
MAX_MARKER_BYTES = 64 << 20


def _is_study(folder: Path) -> bool:
    """Whether ``folder`` holds a motorlab study: a session folder with a manifest or a
    trial file (an export's ``sub-*/ses-*`` folders hold neither).  A folder that cannot be
    listed holds nothing this process could write over."""
    try:
        sessions = StudyLayout(folder).find_sessions()
    except OSError:
        return False
    for session in sessions:
        try:
            if session.manifest_path.exists() or any(
                parse_trial_name(entry.name) for entry in session.path.iterdir()
            ):
                return True
        except OSError:
            return True  # cannot look inside: do not take the risk
    return False


def _export_files(folder: Path) -> list[str]:
    """Every file under ``folder``, relative, sorted (links are not followed)."""
    return sorted(
        p.relative_to(folder).as_posix()
        for p in folder.rglob("*")
        if not p.is_dir() or p.is_symlink()
    )


def _read_marker(folder: Path) -> dict[str, Any] | None:
    path = folder / MARKER_NAME
    try:
        raw = read_regular_file(path, max_bytes=MAX_MARKER_BYTES, what="export marker")
        data = json.loads(raw.decode("utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(data, dict) or data.get("format") != MARKER_FORMAT:
        return None
    files = data.get("files")
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        return None
    return data


def check_out(out: str | Path, study: str | Path, *, force: bool) -> Path:
    """Check that an export of ``study`` may go to ``out``; return ``out`` as a path.

    ``out`` may be missing, an empty folder, or, with ``force``, a folder that holds an
    earlier motorlab export and nothing else (its marker lists every file in it).

    Raises
    ------
    ExportError
        ``out`` is the study, inside it or around it, holds a motorlab study or lies inside
        one (all even with ``force``); is the current folder or holds it; is a file; is a
        non-empty folder without ``force``, or with ``force`` but not holding only an earlier
        export.
    """
    out = Path(out)
    study_root = Path(study).resolve()
    target = out.resolve()
    if target == study_root or study_root in target.parents or target in study_root.parents:
        raise ExportError(
            f"{out}: the export folder must lie outside the study {study}, found them nested"
        )
    for folder in target.parents:
        if _is_study(folder):
            raise ExportError(
                f"{out}: lies inside the motorlab study {folder}; an export never writes into a "
                "study"
            )
    here = Path.cwd().resolve()
    if target == here or target in here.parents:
        # The export is renamed into place: this folder would be swapped for another, and a
        # shell in it left in a deleted folder.
        raise ExportError(
            f"{out}: the export folder must not be the current folder or hold it; give the "
            "name of a new folder"
        )
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise ExportError(f"{out}: expected a folder for the export, found a file or a link")
    if not out.is_dir():
        return out
    try:
        entries = list(out.iterdir())
    except OSError as exc:
        raise ExportError(f"{out}: cannot look inside ({exc.strerror or exc})") from None
    if not entries:
        return out
    if _is_study(out):
        raise ExportError(
            f"{out}: holds a motorlab study (session folders with manifests or trial files); "
            "an export never writes over a study, even with force=True"
        )
    if not force:
        raise ExportError(
            f"{out}: the export folder is not empty; choose another one or pass force=True "
            "to write over it"
        )
    marker = _read_marker(out)
    if marker is None:
        raise ExportError(
            f"{out}: is not an earlier motorlab export (no {MARKER_NAME}); force=True replaces "
            "only an earlier export: choose another folder"
        )
    listed = set(marker["files"]) | {MARKER_NAME}
    extra = [name for name in _export_files(out) if name not in listed]
    if extra:
        raise ExportError(
            f"{out}: holds {len(extra)} files the earlier export did not write (first: "
            f"{extra[0]}); force=True replaces only an earlier export: move them or choose "
            "another folder"
        )
    return out


@contextmanager
def staged_out(out: str | Path, study: str | Path, *, force: bool, to: str) -> Iterator[Path]:
    """A temporary folder beside ``out`` to write the export into; renamed to ``out`` when
    the block ends without an exception, removed when it raises (Ctrl-C included).

    The marker file is written last, listing every file of the export.  With ``force`` an
    earlier export at ``out`` is moved aside, replaced and then deleted.

    Raises
    ------
    ExportError
        As :func:`check_out`; and when the export cannot be written (read-only folder, full
        disk, ...): one line, and nothing is left under ``out``.
    """
    out = check_out(out, study, force=force)
    # Absolute and normalised, so that "." or "x/.." have a name and a parent to write beside.
    final = Path(os.path.abspath(out))
    parent = final.parent
    # The name cut short: a name of the longest length a file system allows stays possible.
    tmp = parent / f".{final.name[:200]}.{secrets.token_hex(4)}.tmp"
    try:
        if parent.exists() and not parent.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, os.strerror(errno.ENOTDIR))
        parent.mkdir(parents=True, exist_ok=True)
        tmp.mkdir()
    except OSError as exc:
        raise ExportError(f"{out}: cannot write the export ({exc.strerror or exc})") from None
    try:
        yield tmp
        _write_marker(tmp, to)
        _publish(tmp, final)
    except OSError as exc:
        if isinstance(exc, MotorlabError):
            raise
        raise ExportError(
            f"{out}: cannot write the export ({exc.strerror or exc}); nothing was written there"
        ) from None
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def _write_marker(folder: Path, to: str) -> None:
    from motorlab import __version__

    data = {
        "format": MARKER_FORMAT,
        "to": to,
        "software_version": __version__,
        "files": _export_files(folder),
    }
    path = folder / MARKER_NAME
    with path.open("w", encoding="utf-8") as fh:
        fh.write(json.dumps(data, indent=1) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def _publish(tmp: Path, out: Path) -> None:
    """Rename the finished export ``tmp`` to ``out``; an earlier export there is replaced."""
    if out.is_dir() and any(out.iterdir()):
        old = out.parent / f".{out.name[:200]}.{secrets.token_hex(4)}.old.tmp"
        os.rename(out, old)
        try:
            os.rename(tmp, out)
        except BaseException:
            os.rename(old, out)
            raise
        shutil.rmtree(old, ignore_errors=True)
    else:
        # rename(2) replaces an empty folder, and fails on one that filled up meanwhile.
        os.rename(tmp, out)
    fsync_dir(out.parent)
