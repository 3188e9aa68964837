"""`motorlab participant STUDY ID`: record what a lab knows about a participant (species, sex,
age, handedness) in the study's ``participants.tsv``, checked and written atomically."""

from __future__ import annotations

from pathlib import Path

import typer


def participant(
    study: Path = typer.Argument(..., metavar="STUDY", help="Study folder.", show_default=False),
    pid: str = typer.Argument(..., metavar="ID", help="Participant id.", show_default=False),
    species: str = typer.Option(None, "--species", metavar="NAME",
                                help="Latin binomial, e.g. 'homo sapiens'."),  # fmt: skip
    sex: str = typer.Option(None, "--sex", metavar="M|F|O|n/a", help="Sex."),
    age: str = typer.Option(None, "--age", metavar="YEARS",
                            help="Age in years (89 or older is written 89+, as BIDS asks)."),  # fmt: skip
    handedness: str = typer.Option(None, "--handedness", metavar="R|L|A|n/a",
                                   help="Handedness."),  # fmt: skip
    force: bool = typer.Option(False, "--force",
                               help="Replace a value the table already holds."),  # fmt: skip
) -> None:
    """Record a participant's species, sex, age and handedness in STUDY/participants.tsv
    (the subject fields of BIDS and NWB exports; nothing is guessed where they are missing).
    With no option, print the participant's row."""
    from motorlab.errors import RecordingError
    from motorlab.recording.layout import (
        MISSING,
        StudyLayout,
        read_participants,
        subject_cell,
        update_participant,
        validate_label,
    )  # fmt: skip

    layout = StudyLayout(study)
    if not study.is_dir():
        raise RecordingError(f"{study}: no such study folder")
    label = validate_label(pid.removeprefix("sub-"), "participant id")
    given = {"species": species, "sex": sex, "age": age, "handedness": handedness}
    cells = {name: subject_cell(name, value) for name, value in given.items() if value is not None}
    row = read_participants(layout.participants_path).get(label)
    if row is None and not layout.participant_dir(label).is_dir():
        raise RecordingError(f"{study}: no participant {label!r} (no sub-{label} folder and no row)")
    row = row or {}
    if cells:
        held = [f"{n} {row[n]!r}" for n, v in cells.items()
                if row.get(n, MISSING) not in (MISSING, v)]  # fmt: skip
        if held and not force:
            raise RecordingError(
                f"participants.tsv: sub-{label} already has {', '.join(held)}; "
                "--force replaces it"
            )
        update_participant(layout.participants_path, label, cells)
        row = read_participants(layout.participants_path)[label]
    typer.echo("\t".join(f"{k}={v}" for k, v in {"participant_id": f"sub-{label}", **row}.items()))
