"""What an export needs to know about a task, declared by the task: :class:`ExportView`.

The export room names no task.  A trial file says which task recorded it by its sample
schema's name (``record.schema_name``); the command line collects every installed task's view
(``Task.export_view``) into a mapping from that schema name to the view and passes it to
:func:`motorlab.export.export_study`.  A trial whose schema no view claims is left out, named.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from motorlab.errors import ExportError


@dataclass(frozen=True, eq=False)
class BidsView:
    """What a task's trials look like in a BIDS motion dataset.

    Attributes
    ----------
    channels : mapping
        Sample field -> (component, type, tracked point, units, description) of its
        ``_channels.tsv`` row, for every field of the task's layout in order; a
        :class:`Codes` description lists the field's codes from the file.
    event_columns : mapping
        The ``_events.tsv`` columns after ``onset``, ``duration``, ``sample`` (from
        ``trial_type`` on; ``details`` follows), with their descriptions.
    instructions : str
        The sidecar's ``Instructions``.
    sidecar : callable
        Checked metadata (``ExportView.read_info``'s) -> the task's own sidecar entries.
    event_cells : callable
        ``(event, rest, info, kind, where)`` -> the cells of the task's event columns after
        ``trial_type`` (it may pop from ``rest``, the fields left for ``details``).
    readme_title, readme_lines : str, tuple of str
        What the dataset's README says of the task.
    """

    channels: Mapping[str, tuple]
    event_columns: Mapping[str, Any]
    instructions: str
    sidecar: Callable[[Any], dict]
    event_cells: Callable[[dict, dict, Any, str, str], list[str]]
    readme_title: str
    readme_lines: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class CsvView:
    """A task's index table of a CSV export (one row per trial).

    Attributes
    ----------
    index_name : str
        Its file name (``trials.csv``).
    columns : tuple of str
        The task's own columns, between the file columns and the protocol columns.
    fields : callable
        Checked metadata -> those columns' cells.
    """

    index_name: str
    columns: tuple[str, ...]
    fields: Callable[[Any], dict]


def no_feedback(info: Any) -> None:
    """No feedback event after a trial (the default of :attr:`NwbView.feedback`)."""
    return None


@dataclass(frozen=True, eq=False)
class NwbView:
    """What a task's sessions hold in an NWB file besides what every task shares.

    Attributes
    ----------
    columns : tuple of (name, description)
        The task's columns of the trials table, before the common ones.
    row : callable
        A loaded trial -> its cells of those columns (raises naming a mistyped value).
    frame : str
        The reference frame of every spatial series.
    series : tuple
        Every time series: (where, name, sample fields, unit, description); ``where`` is
        ``position`` (a SpatialSeries in acquisition/Position), ``acquisition``, ``stimulus``
        (``stimulus/spatial`` for a SpatialSeries) or ``behavior`` (processing/behavior).
    behavior : str
        What processing/behavior holds.
    feedback : callable
        Checked metadata -> the fields of the feedback event after the trial, or None
        (default :func:`no_feedback`: a task whose trials give none).
    """

    columns: tuple[tuple[str, str], ...]
    row: Callable[[Any], dict]
    frame: str
    series: tuple[tuple[str, str, tuple[str, ...], str, Any], ...]
    behavior: str
    feedback: Callable[[Any], dict | None] = no_feedback


@dataclass(frozen=True, eq=False)
class ExportView:
    """One task's face to the exports.

    Attributes
    ----------
    task : str
        The task's name, as exports label its trials (NWB, CSV index, dataset README).
    session_key : str
        The trial metadata key holding the ``ses-`` label (``"seating"``, ``"session"``).
    read_info : callable
        The trial metadata -> the checked record of what the exports read from it (raises a
        :class:`~motorlab.errors.MotorlabError` naming a missing or mistyped field).
    bids : BidsView, optional
        Its BIDS motion channels, events, sidecar entries and README text.
    nwb : NwbView, optional
        Its trials-table columns and time series in an NWB file.
    csv : CsvView, optional
        Its index table of a CSV export.  A format whose view a task leaves out leaves its
        trials out of that format's exports, saying so (MATLAB files need none).
    """

    task: str
    session_key: str
    read_info: Callable[[dict], Any]
    bids: BidsView | None = None
    nwb: NwbView | None = None
    csv: CsvView | None = None
    status: Callable[[Any], Any] | None = None

    def part(self, name: str) -> Any:
        """Its ``bids``, ``nwb`` or ``csv`` view.

        Raises
        ------
        ExportError
            The task declares none for that format (the trial is left out, saying so).
        """
        part = {"bids": self.bids, "nwb": self.nwb, "csv": self.csv}[name]
        if part is None:
            raise ExportError(f"the {self.task} task declares no {name.upper()} export")
        return part


#: Sample schema name -> the view of the task that records it.
Views = Mapping[str, ExportView]


def view_of(views: Views, schema_name: str) -> ExportView:
    """The view of the task whose trials hold ``schema_name`` samples.

    Raises
    ------
    ExportError
        No installed task records such samples (the trial is left out, named).
    """
    try:
        return views[schema_name]
    except KeyError:
        known = ", ".join(sorted(views)) or "none"
        raise ExportError(
            f"samples of {schema_name!r}: no installed task records them (known: {known})"
        ) from None


@dataclass(frozen=True)
class Codes:
    """A description that lists a coded field's values, named as the file's own schema names
    them (``"trial phase: 0 hold, 1 movement, ..."``), so no export restates a task's codes."""

    what: str
    field: str
    end: str = ""

    def text(self, codes: Mapping[str, Mapping[int, str]]) -> str:
        """The description, with ``codes`` (a layout's ``codes``) for :attr:`field`."""
        listed = ", ".join(f"{k} {v}" for k, v in codes.get(self.field, {}).items())
        return f"{self.what}: {listed}{self.end}"


def describe(text: str | Codes, codes: Mapping[str, Mapping[int, str]]) -> str:
    """``text``, or a :class:`Codes` description resolved with a layout's ``codes``."""
    return text.text(codes) if isinstance(text, Codes) else text
