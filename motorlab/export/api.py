"""One entry point for every export format."""

from __future__ import annotations

from pathlib import Path

from motorlab.errors import ExportError, did_you_mean
from motorlab.export.common import ExportResult, Progress
from motorlab.export.view import Views

#: Export formats, as ``export_study(to=...)`` takes them.
FORMATS = ("bids-motion", "csv", "mat", "nwb")


def export_study(
    study: str | Path,
    out: str | Path,
    *,
    to: str,
    views: Views,
    jobs: int | None = None,
    force: bool = False,
    allow_unverified: bool = False,
    progress: Progress | None = None,
) -> ExportResult:
    """Export ``study`` into ``out`` in the format ``to`` (one of :data:`FORMATS`).

    Parameters
    ----------
    study : path-like
        A motorlab study folder.
    out : path-like
        The export folder: created, or empty; with ``force``, a folder holding an earlier
        motorlab export (and nothing else) is replaced.  Never a study, nor inside the study
        or around it.  The export is written beside it and renamed into place when complete.
    views : mapping, keyword-only
        Sample schema name -> the :class:`~motorlab.export.view.ExportView` of the task that
        records it (the command line collects every installed task's); a trial of a schema
        it lacks is left out.
    to : {"bids-motion", "csv", "mat", "nwb"}
        See :func:`~motorlab.export.bids.export_bids`,
        :func:`~motorlab.export.tabular.export_csv`, :func:`~motorlab.export.tabular.export_mat`,
        :func:`~motorlab.export.nwb.export_nwb` (needs pynwb: ``pip install "motorlab[nwb]"``).
    jobs : int, optional
        Worker processes (default: one per core; 1 runs in this process).
    force : bool
        Replace an earlier export at ``out``.
    allow_unverified : bool
        Export trials that cannot be verified against their session manifest (no manifest,
        not listed, no checksum), marked unverified, instead of leaving them out.
    progress : callable, optional
        ``progress(stage, done, total)`` as trials (``mat``, ``nwb``: sessions) finish.

    Returns
    -------
    ExportResult
        What was written, every file left out (``problems``) and every trial exported
        unverified (``unverified``), with the reason.

    Raises
    ------
    ExportError
        Unknown format, pynwb missing for ``nwb``, no study, an output folder in the way, an
        export that cannot be written (nothing is left under ``out`` then).  Bad trial files never raise: they are
        in ``ExportResult.problems``.
    """
    if to == "bids-motion":
        from motorlab.export.bids import export_bids as run
    elif to == "csv":
        from motorlab.export.tabular import export_csv as run
    elif to == "mat":
        from motorlab.export.tabular import export_mat as run
    elif to == "nwb":
        from motorlab.export.nwb import export_nwb as run
    else:
        raise ExportError(
            f"export format: expected one of {', '.join(FORMATS)}, found {to!r}"
            + did_you_mean(to, FORMATS)
        )
    return run(
        study,
        out,
        views=views,
        jobs=jobs,
        force=force,
        allow_unverified=allow_unverified,
        progress=progress,
    )
