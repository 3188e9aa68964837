"""The message schemas written into every trial file, kept in the package as text.

These strings are the canonical schemas of what every trial file holds besides its task's
samples (``LoopTiming``, the event JSON schema) and of the ``Sample`` message (resonance).  A
task's sample message is a :class:`~motorlab.recording.samples.SampleLayout` the task declares
(the reaching task's ``ReachSample`` lives in ``motorlab.tasks.reaching.layout``).
``data_schema/`` at the repository root holds the same texts as files (``Sample.msg``,
``ReachSample.msg``, ``LoopTiming.msg``, ``event.schema.json``) for people and tools that
browse the repository; a test fails when they differ (:func:`export_schema_files` rewrites
them).

The ros2msg schemas describe fixed-size CDR messages (little-endian, no strings, no
sequences), so Foxglove and the ROS 2 tooling decode them natively while motorlab decodes a
whole chunk at once with numpy.  Changing a schema changes the file format: bump
:data:`FORMAT_VERSION` and regenerate the golden files on purpose.

A file holds the sample channel of one task, and its schema text: the reader derives the row
from that text, so it reads any task's file without knowing the task (the schema name tells
the task apart, for whoever holds the task registry).  ``ReachSample`` was added without a
version bump: it changes no existing schema or layout, resonance files stay byte-identical.

Format 2 adds ``envelope`` to the sample schemas: the 0..1 fade factor the safety guard
applied to the task's force at each tick (placed after the last float64, so the CDR layout
still needs no padding).  The schema names stay; the file's header says ``motorlab-trial/2``
and its schema text is the format 2 text.  Files of format 1 (header ``motorlab-trial/1``, no
``envelope`` field) still read: their ticks get a NaN envelope (not recorded), placed where
format 2 puts it.  A motorlab of format 1 refuses a format 2 file in one line (its schema text
is not one it reads) rather than misreading it.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from motorlab.errors import RecordingError
from motorlab.recording.samples import SampleLayout

#: Written as the MCAP header's ``library`` field; bump when the layout or a schema changes.
FORMAT_VERSION = 2
LIBRARY = f"motorlab-trial/{FORMAT_VERSION}"
PROFILE = "ros2"

SAMPLE_SCHEMA_NAME = "motorlab_msgs/msg/Sample"
TIMING_SCHEMA_NAME = "motorlab_msgs/msg/LoopTiming"
EVENT_SCHEMA_NAME = "motorlab_msgs/Event"

SAMPLE_TOPIC = "/sample"
TIMING_TOPIC = "/loop_timing"
EVENT_TOPIC = "/events"

SAMPLE_MSG = """\
# motorlab_msgs/msg/Sample: one haptic tick of a motorlab trial, SI units.
# One message per tick at the haptic rate; the MCAP log time is t_s in nanoseconds and the
# MCAP sequence number is the tick index within the trial.

# Values of `system`: which of the trial's virtual systems governs this tick.
uint8 SYSTEM_FIRST=0
uint8 SYSTEM_SECOND=1

# Values of `phase`: where in the trial this tick is.
uint8 PHASE_BEFORE_SWITCH=0
uint8 PHASE_AFTER_SWITCH=1
uint8 PHASE_RAMP_DOWN=2

float64 t_s          # time since the start of the trial (s)
float64 x1_m         # hand (block 1) position along the task axis (m)
float64 v1_m_s       # hand velocity (m/s)
float64 x2_m         # virtual block 2 position (m)
float64 v2_m_s       # block 2 velocity (m/s)
float64 a2_m_s2      # block 2 acceleration (m/s^2)
float64 force_n      # force F of the virtual system on the hand (N)
float64 force_cmd_n  # x force actually commanded, after the safety limits (N)
float64 y_m          # hand position across the task axis (m)
float64 force_y_n    # y-constraint force commanded (N)
float64 envelope     # fade factor 0..1 of the task's force (in from the start, out to the end)
uint8 system         # SYSTEM_FIRST before the catch switch, SYSTEM_SECOND after it
uint8 phase          # PHASE_BEFORE_SWITCH (also single-system trials), _AFTER_SWITCH, _RAMP_DOWN
"""

LOOP_TIMING_MSG = """\
# motorlab_msgs/msg/LoopTiming: how one tick of the haptic loop ran.
# One message per tick; the MCAP log time is t_s in nanoseconds.

float64 t_s        # time of the tick since the start of the trial (s)
float64 period_s   # actual time since the previous tick (s)
float64 busy_s     # time spent computing the tick (s)
uint8 overrun      # 1 when the tick missed its deadline, else 0
"""

EVENT_SCHEMA_JSON = """\
{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "motorlab trial event",
  "description": "Something that happened during a trial, at time t_s since its start.",
  "type": "object",
  "properties": {
    "t_s": {
      "type": "number",
      "minimum": 0,
      "description": "time since the start of the trial (s)"
    },
    "type": {
      "type": "string",
      "pattern": "^[a-z][a-z0-9_]*$",
      "description": "start, switch, end, abort, safety, pause, resume, or another lower-case word"
    }
  },
  "required": ["t_s", "type"],
  "additionalProperties": true
}
"""


#: The ``Sample`` message: the row of the resonance loop and analysis, which still live in the
#: shared rooms (so it is declared here, where they may import it; the resonance task declares
#: it as its layout).  Files from before tasks had names hold it.
SAMPLE_LAYOUT = SampleLayout(SAMPLE_SCHEMA_NAME, SAMPLE_TOPIC, SAMPLE_MSG)

#: File name under ``data_schema/`` -> canonical text, for the schemas of every trial file
#: (the tasks' sample messages are added by :func:`schema_files`).
SCHEMA_FILES: dict[str, str] = {
    "Sample.msg": SAMPLE_MSG,
    "LoopTiming.msg": LOOP_TIMING_MSG,
    "event.schema.json": EVENT_SCHEMA_JSON,
}


def schema_file_name(layout: SampleLayout) -> str:
    """``Sample.msg``: the ``data_schema/`` file of a sample layout (its message's name)."""
    return layout.schema_name.rsplit("/", 1)[-1] + ".msg"


def schema_files(layouts: Iterable[SampleLayout] = ()) -> dict[str, str]:
    """:data:`SCHEMA_FILES` and the ``.msg`` text of every layout in ``layouts``, by file name.

    Raises
    ------
    RecordingError
        Two layouts would write one file name with different texts.
    """
    files = dict(SCHEMA_FILES)
    for layout in layouts:
        name = schema_file_name(layout)
        if files.setdefault(name, layout.text) != layout.text:
            raise RecordingError(f"data_schema/{name}: two sample layouts of that name differ")
    return dict(sorted(files.items()))


def export_schema_files(folder: str | Path, layouts: Iterable[SampleLayout] = ()) -> list[Path]:
    """Write :func:`schema_files` of ``layouts`` into ``folder`` (UTF-8, LF line ends).

    Returns the paths written.  ``tests/recording/test_golden.py`` says how to pass every
    installed task's layout.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in schema_files(layouts).items():
        target = folder / name
        target.write_bytes(text.encode("utf-8"))
        written.append(target)
    return written

