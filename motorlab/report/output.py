"""Writing a report's files: the output names checked first, then each file in its format.

Every task's report hook ends the same way: :func:`check_outputs` refuses a name that is not
``.html`` or ``.pdf`` before any work is done, and :func:`write_documents` writes one
:class:`~motorlab.report.document.Report` to each file and says which replaced an existing one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from motorlab.errors import UsageError

#: The report formats, by file suffix.
REPORT_SUFFIXES = (".html", ".pdf")


def check_outputs(outputs: Sequence[str | Path]) -> list[Path]:
    """Validate report output names (.html or .pdf) before any work is done.

    Raises
    ------
    UsageError
        No name given, or one whose suffix is not a report format (named with its suffix).
    """
    if not outputs:
        raise UsageError("outputs: expected at least one report file (.html or .pdf)")
    paths = [Path(p) for p in outputs]
    for p in paths:
        if p.suffix.lower() not in REPORT_SUFFIXES:
            raise UsageError(
                f"{p}: expected a report file name ending in .html or .pdf, found "
                f"'{p.suffix or 'no suffix'}'"
            )
    return paths


@dataclass(frozen=True)
class ReportWritten:
    """What a report writer did: ``paths`` written, those of them that ``replaced`` an
    existing file, and the parts the report had to leave out (``missing``, one line each)."""

    paths: tuple[Path, ...]
    replaced: tuple[Path, ...]
    missing: tuple[str, ...]


def write_documents(report, outputs: Sequence[str | Path]) -> ReportWritten:
    """Write ``report`` (a :class:`~motorlab.report.document.Report`) to every output file.

    The suffix picks the format (``.pdf``: :func:`motorlab.report.pdf.write_pdf`, ``.html``:
    :func:`motorlab.report.html.write_html`); the names are checked with :func:`check_outputs`.
    """
    from motorlab.report.html import write_html
    from motorlab.report.pdf import write_pdf

    paths = check_outputs(outputs)
    replaced = tuple(p for p in paths if p.exists())
    for p in paths:
        (write_pdf if p.suffix.lower() == ".pdf" else write_html)(report, p)
    return ReportWritten(tuple(paths), replaced, tuple(report.missing))
