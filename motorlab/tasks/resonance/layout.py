"""The resonance task's per-tick sample message, ``motorlab_msgs/msg/Sample``, and its summary.

The message itself is declared in the recording room
(:data:`motorlab.recording.schemas.SAMPLE_LAYOUT`): the resonance trial loop and analysis still
live in the shared rooms, which may not import a task, and files from before tasks had names
hold it.  This module is where the task declares it as its layout, and what ``motorlab
inspect`` adds for a resonance trial.
"""

from __future__ import annotations

from motorlab.recording import SAMPLE_LAYOUT, TrialRecord
from motorlab.recording.summary import optional_float, system_names

#: The layout resonance trials are recorded with (its ring fields are the loop's default).
LAYOUT = SAMPLE_LAYOUT


def describe_trial(record: TrialRecord) -> list[str]:
    """The line ``motorlab inspect`` prints for a resonance trial: the systems it felt.

    A catch trial names its catch system (the last), the ones before it and the switch time.
    """
    meta = record.metadata
    systems = system_names(meta.get("systems"))
    if not systems:
        text = "not recorded"
    elif meta.get("kind") == "catch" and len(systems) > 1:
        switch = optional_float(meta.get("switch_time_s"))
        at = f" at {switch:g} s" if switch is not None else ""
        text = f"catch system {systems[-1]} (from {', '.join(systems[:-1])}{at})"
    else:
        text = ", ".join(systems)
    return ["systems:     " + text]
