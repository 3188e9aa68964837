"""One entry point for every export format."""

from __future__ import annotations

from pathlib import Path

from motorlab.errors import ExportError, did_you_mean
from motorlab.export.common import ExportResult, Progress

#: Export formats, as ``export_study(to=...)`` takes them.
FORMATS = ("bids-motion", "csv", "mat")


def export_study(
    study: str | Path,
    out: str | Path,
    *,
    to: str,
    jobs: int | None = None,
    force: bool = False,
    progress: Progress | None = None,
) -> ExportResult:
    """Export ``study`` into ``out`` in the format ``to`` (one of :data:`FORMATS`).

    Parameters
    ----------
    study : path-like
        A motorlab study folder.
    out : path-like
        The export folder: created, or empty; a non-empty one only with ``force`` (files of
        the same names are replaced, others kept).  Never inside the study, nor around it.
    to : {"bids-motion", "csv", "mat"}
        See :func:`~motorlab.export.bids.export_bids`,
        :func:`~motorlab.export.tabular.export_csv`, :func:`~motorlab.export.tabular.export_mat`.
    jobs : int, optional
        Worker processes (default: one per core; 1 runs in this process).
    progress : callable, optional
        ``progress(stage, done, total)`` as trials (``mat``: sessions) finish.

    Returns
    -------
    ExportResult
        What was written and every trial left out, with the reason.

    Raises
    ------
    ExportError
        Unknown format, no study, an output folder in the way.  Bad trial files never raise:
        they are in ``ExportResult.problems``.
    """
    if to == "bids-motion":
        from motorlab.export.bids import export_bids as run
    elif to == "csv":
        from motorlab.export.tabular import export_csv as run
    elif to == "mat":
        from motorlab.export.tabular import export_mat as run
    else:
        raise ExportError(
            f"export format: expected one of {', '.join(FORMATS)}, found {to!r}"
            + did_you_mean(to, FORMATS)
        )
    return run(study, out, jobs=jobs, force=force, progress=progress)
