"""The priority a device controller, or ``motorlab device check``, runs at in the tests: a
raised one, where this machine allows it.

A lab's controller runs beside motorlab's loop at a real-time priority (motorlab's own loop
process asks for SCHED_FIFO, else nice -10: :mod:`motorlab.session.rtloop`), often on a machine
of its own.  The reference controller the udp tests start is a plain Python process: on a loaded
test machine (a load of 24-30 on two cores) it went unscheduled for more than motorlab's 50 ms
link timeout, again and again, and the session, rightly, gave up after three trials in a row
were dropped.  Started with :func:`raised_priority` as its ``preexec_fn``, it asks for what the
loop asks for (SCHED_FIFO, else nice -10); it still keeps its own rate, and a machine that
allows neither runs it as before.

``motorlab device check`` runs its 1 kHz loop in the command's own process, at the priority it
was started with (a lab runs it on an otherwise idle machine).  At a load of 25-33 it missed
so many periods that the simulated Touch's servo was measured at 787-1073 Hz and refused, in
every loaded run, and once a pulse's displacement was two thirds of F / k.
"""

from __future__ import annotations

import os

#: The real-time priority asked for, and the nice value where SCHED_FIFO is refused: what
#: motorlab's loop process asks for (:func:`motorlab.session.rtloop.raise_priority`).
CONTROLLER_FIFO = 10
CONTROLLER_NICE = -10


def aborted_by_a_loaded_machine(said: str) -> bool:
    """Whether a session's output says it stopped because three trials in a row were dropped
    for a link loss or a missed deadline: what a loaded machine causes, and the one ending a
    test may resume a session for (any other stop is the test's failure)."""
    return any(
        f"trials in a row stopped early ({why})" in said for why in ("link_lost", "watchdog")
    )


def raised_priority() -> None:
    """SCHED_FIFO :data:`CONTROLLER_FIFO` for this process where allowed, else the nice value
    :data:`CONTROLLER_NICE` (a child's ``preexec_fn``: threads it starts inherit it); never
    fails (a machine that allows neither runs it as before).  Only ``os`` calls: a
    ``preexec_fn`` runs between fork and exec, where a library load could deadlock (the reason
    it is not :func:`motorlab.session.rtloop.raise_priority`, which also sets the timer slack
    through ctypes)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(CONTROLLER_FIFO))
        return
    except (AttributeError, OSError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, CONTROLLER_NICE)
    except (AttributeError, OSError):
        pass
