"""Upper bounds that the protocol, the session, the trial files and the reader all honour.

One place for every ceiling that more than one room relies on: ``protocol validate`` refuses a
protocol that exceeds them, the study layout names runs within them, and the trial-file reader
derives from them how many bytes a trial can hold, so it checks a file's declared sizes before
it allocates anything.  Every room may import this module (like :mod:`motorlab.errors`).
"""

from __future__ import annotations

#: Run numbers are written with four digits (``run-0001``); runs count from 1.
RUN_DIGITS = 4
MAX_RUN = 10**RUN_DIGITS - 1
#: A session (one seating: learning, extensions, catch and wash-out trials) has at most one
#: trial per run number.
MAX_TRIALS_PER_SESSION = MAX_RUN

#: The haptic loop's rate.  The task needs 500 Hz and 1 kHz; desktop haptic devices update at
#: most a few kHz, and the reader's memory bound below scales with this.
MAX_HAPTIC_HZ = 2000.0
#: Any one trial, learning, wash-out or catch.  The reference task's longest is 20 s.
MAX_TRIAL_DURATION_S = 120.0
#: Ticks one trial file may hold: the longest trial at the highest rate, plus a quarter for the
#: force ramp-down after an abort, pauses and timing jitter.
MAX_TICKS_PER_TRIAL = int(MAX_HAPTIC_HZ * MAX_TRIAL_DURATION_S * 1.25)
#: Events (start, switch, end, safety trips, ...) one trial file may hold.
MAX_EVENTS_PER_TRIAL = 10_000

#: Forces a desktop haptic device renders continuously stay below this; a protocol may set a
#: higher force limit only with ``safety.high_force_acknowledged: true``.
HIGH_FORCE_N = 20.0

#: Protocol files larger than this are refused before they are read.
MAX_PROTOCOL_BYTES = 1_000_000

#: Participants in one study, simulated or planned (``simulate -n``, ``power --participants``,
#: ``demo``).  Motor-learning studies run tens; a power curve past a few hundred says nothing
#: new, and every participant costs a simulated session per seating.  Each count is checked
#: before anything is allocated for it.
MAX_PARTICIPANTS = 1000

#: What a Linux file system holds: one path component (NAME_MAX) and a whole path passed to
#: the kernel (PATH_MAX), in bytes of the file-system encoding.  A folder a command writes is
#: checked against both before anything is written (a file system may allow less; its own
#: ``pathconf`` value is used when it does).
NAME_MAX_BYTES = 255
PATH_MAX_BYTES = 4096
#: The longest path a study or an export writes below its own folder, in bytes: two folders
#: and a trial file named from two 64-character ids, as a temporary name (``.<name>.<random>.tmp``).
OUTPUT_DEPTH_BYTES = 512

#: Device configuration and simulated-participant parameter files larger than this are refused
#: before they are read (the shipped ones are well under 2 kB).
MAX_DEVICE_FILE_BYTES = 100_000

#: The strongest pulse ``motorlab device check`` renders, N, whatever the configuration allows:
#: enough to move a lightly held handle a few mm, far below what any desktop device renders.
MAX_CHECK_FORCE_N = 2.0
#: The slowest loop ``motorlab device check`` runs, Hz (the fastest is :data:`MAX_HAPTIC_HZ`):
#: its 50 ms force ramp spans 5 ticks here, and a slower loop renders no stable force.
MIN_CHECK_RATE_HZ = 100.0

#: The longest fade-in of a task's force a protocol may declare, s.
MAX_RAMP_UP_S = 2.0
#: The longest ramp of the force to zero after a trip: the session promises zero within 100 ms.
MAX_RAMP_DOWN_S = 0.1

#: Default bound on the rate of change of the commanded force, N/s (per tick: this over the
#: haptic rate, 0.4 N at 500 Hz and 0.2 N at 1 kHz).  Chosen from data: the largest change of
#: the commanded force from one tick to the next over normal trials (tick 0, the catch switch,
#: the trial's end and trips left out) was 53 N/s for resonance (the shipped protocol's six
#: seatings, adaptive and phenomenological participants, 500 Hz and 1 kHz: 52.9, 38.3 and
#: 26.8 N/s) and 85 N/s for reaching (the shipped reaching protocols with their curl fields
#: and channels of 2000 and 3000 N/m, the simulated learner at 1 kHz: 78 and 85 N/s).  200 N/s
#: is 2.4 times the larger, and lets the ramp after a trip bring the 20 N that needs no
#: acknowledgement to zero in 100 ms.
DEFAULT_MAX_FORCE_RATE_N_PER_S = 200.0
