"""The report of ``motorlab device check``: its path checked before the check, then written.

The report is one JSON file (format :data:`REPORT_FORMAT`), written under a temporary name and
linked into place, so a full disk or a crash never leaves a truncated report under its name.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

from motorlab.errors import DataExistsError, SessionError, UsageError

if TYPE_CHECKING:
    from motorlab.session.devicecheck import CheckResult

__all__ = ["REPORT_FORMAT", "check_report_path", "write_check_report"]

#: Report format stamped in every report file.
REPORT_FORMAT = "motorlab-device-check/1"


def check_report_path(path: Path, *, overwrite: bool = False) -> None:
    """Refuse a report path the check could not write to, before the check runs.

    The name must fit the file system (``NAME_MAX``), its folder must exist and take a new
    file, and an existing report is replaced only with ``overwrite`` (and only if it is a
    regular file).

    Raises
    ------
    DataExistsError
        A report is already there and ``overwrite`` is False.
    UsageError
        Anything else, in one line naming the path.
    """
    import errno
    import os
    import stat
    import tempfile

    from motorlab._util import describe_file_type

    path = Path(path)
    name = path.name
    if name in ("", ".", ".."):
        raise UsageError(f"{path}: expected a file name for the report, found a folder")
    folder = path.parent
    try:
        name_max = os.pathconf(folder if folder.is_dir() else ".", "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    size = len(os.fsencode(name))
    if size > name_max:
        raise UsageError(f"{path}: expected a file name of at most {name_max} bytes, found {size}")
    try:
        st = os.stat(folder)
    except OSError as exc:
        raise UsageError(f"{path}: the folder {folder} cannot be used ({exc.strerror})") from None
    if not stat.S_ISDIR(st.st_mode):
        raise UsageError(f"{path}: expected {folder} to be a folder, found "
                         f"{describe_file_type(st.st_mode)}")  # fmt: skip
    try:
        existing = os.lstat(path)
    except FileNotFoundError:
        existing = None
    except OSError as exc:
        raise UsageError(f"{path}: cannot be used for the report ({exc.strerror})") from None
    if existing is not None:
        if not stat.S_ISREG(existing.st_mode):
            raise UsageError(f"{path}: expected a report file, found "
                             f"{describe_file_type(existing.st_mode)}")  # fmt: skip
        if not overwrite:
            raise DataExistsError(
                f"{path}: a device check report is already there (overwrite=True replaces it)"
            )
    try:  # the folder takes a new file (not read-only, permissions, ...)
        fd, probe = tempfile.mkstemp(prefix=".device-check-", suffix=".tmp", dir=folder)
    except OSError as exc:
        why = exc.strerror or errno.errorcode.get(exc.errno or 0, str(exc))
        raise UsageError(f"{path}: cannot write a report in {folder} ({why})") from None
    os.close(fd)
    os.unlink(probe)


def write_check_report(
    result: CheckResult, path: Path, *, context: dict | None = None, overwrite: bool = False
) -> None:
    """Write ``result`` as JSON (format :data:`REPORT_FORMAT`), with ``context`` (config, time).

    The file is written under a temporary name in the same folder, flushed to disk and then
    linked into place (replacing an existing report only with ``overwrite``), so a full disk
    or a crash never leaves a truncated report under its name.

    Raises
    ------
    DataExistsError
        A report appeared at ``path`` meanwhile and ``overwrite`` is False.
    SessionError
        The report could not be written (one line with the reason).
    """
    import os
    import tempfile

    from motorlab import __version__

    record = {
        "format": REPORT_FORMAT,
        "software_version": __version__,
        **(context or {}),
        "device": result.device,
        "pulse_force_n": result.pulse_force_n,
        "passed": result.passed,
        "steps": [asdict(s) for s in result.steps],
    }
    text = json.dumps(record, indent=2, allow_nan=False) + "\n"
    path = Path(path)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=".device-check-", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        if overwrite:
            os.replace(tmp, path)
        else:
            os.link(tmp, path)  # never replaces a file that appeared meanwhile
            os.unlink(tmp)
        tmp = None
    except FileExistsError:
        raise DataExistsError(f"{path}: a device check report is already there") from None
    except OSError as exc:
        raise SessionError(f"{path}: cannot write the report ({exc.strerror or exc})") from None
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
