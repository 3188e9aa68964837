"""One trial, tick by tick: read the hand, step the engine, constrain y, apply safety, command.

Every trial declares its force envelope to the safety guard at its start: the force fades in
over the guard's ``ramp_up_ticks`` from tick 0 and out over its ``ramp_ticks`` to exactly zero
on the trial's last tick (the trial's duration is unchanged: the fades lie inside it), and the
catch switch is declared as the trial's one permitted force step.  The envelope of every tick
is recorded (``envelope`` in the samples).

:class:`TickLoop` is the single implementation of a tick.  ``motorlab simulate`` drives it as
fast as the machine allows; the live session drives it from its paced real-time process.  Open-
loop devices (a phenomenological participant, whose hand does not react to force) may hand over
their whole trial at once; :func:`run_trial` then simulates the engine vectorised and runs the
safety guard over the trial's arrays (:meth:`~motorlab.session.safety.SafetyGuard.apply_arrays`,
whose every tick that engages a limit is the per-tick :meth:`~motorlab.session.safety.SafetyGuard.apply`
itself), so the commanded forces, envelope, phases and events are those of the per-tick guard.
Live sessions always run :class:`TickLoop`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from motorlab.devices.base import Device, HandState, TrialInfo
from motorlab.engine import Simulator, VirtualSystem, simulate
from motorlab.recording.model import SAMPLE_DTYPE, Phase, empty_samples, empty_timing
from motorlab.session.constraint import YConstraint
from motorlab.session.safety import SafetyGuard

_INF = math.inf


@dataclass(frozen=True)
class TrialSpec:
    """Everything the loop needs to know about one trial (systems already resolved)."""

    participant: str
    seating: str
    run: int
    kind: str
    systems: tuple[VirtualSystem, ...]
    system_names: tuple[str, ...]
    duration_s: float
    rate_hz: float
    switch_time_s: float | None = None
    feedback: bool = False
    block: int | None = None
    position: int | None = None

    @property
    def n_ticks(self) -> int:
        return round(self.duration_s * self.rate_hz)

    @property
    def switch_tick(self) -> int | None:
        if self.switch_time_s is None or len(self.systems) < 2:
            return None
        return round(self.switch_time_s * self.rate_hz)

    def declare_envelope(self, guard: SafetyGuard) -> None:
        """Tell the (reset) guard this trial's envelope: in from tick 0, out to zero on the last
        tick; the force may step at the catch switch only (the paradigm's own step)."""
        guard.schedule(onset_tick=0, end_tick=self.n_ticks - 1)
        if self.switch_tick is not None:
            guard.allow_step("catch switch", self.switch_tick / self.rate_hz)

    def make_loop(
        self, device: Device, *, guard: SafetyGuard, constraint: YConstraint, method: str = "exact"
    ) -> TickLoop:
        """This trial's :class:`TickLoop` (:class:`~motorlab.session.rtloop.LoopTrial`)."""
        return TickLoop(self, device, guard=guard, constraint=constraint, method=method)

    def info(self) -> TrialInfo:
        switch_s = self.switch_time_s if self.switch_tick is not None else None
        return TrialInfo.of(self, systems=self.systems, switch_time_s=switch_s)


@dataclass
class TrialData:
    """The arrays and events of a finished (or aborted) trial."""

    samples: np.ndarray
    timing: np.ndarray
    events: list = field(default_factory=list)
    aborted: bool = False


class TickLoop:
    """The per-tick work of one trial, writing into preallocated arrays.

    Call :meth:`tick` with consecutive indices from 0; read ``samples[: ticks_done]``.  Nothing
    here allocates numpy arrays per tick or touches a file.  A resonance trial always runs its
    whole duration (``done`` stays False).
    """

    done = False

    def __init__(
        self,
        spec: TrialSpec,
        device: Device,
        *,
        guard: SafetyGuard,
        constraint: YConstraint,
        method: str = "exact",
    ) -> None:
        self.spec = spec
        self.device = device
        self.guard = guard
        self.constraint = constraint
        self.sim = Simulator(spec.systems[0], spec.rate_hz, method=method)
        spec.declare_envelope(guard)
        self.samples = empty_samples(spec.n_ticks)
        self.timing = empty_timing(spec.n_ticks)
        self.ticks_done = 0
        self._dt = 1.0 / spec.rate_hz
        self._switch = spec.switch_tick if spec.switch_tick is not None else -1
        self._system_code = 0
        self.events: list[dict] = []
        # A bridge device (udp) that has lost its link renders nothing; command and record zero.
        self._has_link = device.capabilities.has_link
        self._x1_finite = 0.0
        self._v1_finite = 0.0
        # (t, x1, v1, x2, v2, a2, f, fx_cmd, y, fy_cmd, envelope, system, phase) of the last tick.
        self.last_row: tuple = (0.0,) * 11 + (0, 0)

    def tick(self, i: int) -> tuple[float, float]:
        """Run tick ``i`` and return the commanded (fx, fy) in N."""
        t = i * self._dt
        hand: HandState = self.device.read(t)
        x1, v1 = hand.x_m, hand.v_m_s
        # The guard trips on a non-finite hand (and the trial is dropped); the engine never
        # sees it: it keeps the last finite input, or starts from the centre at rest.
        if -_INF < x1 < _INF and -_INF < v1 < _INF:
            ex1 = self._x1_finite = x1
            ev1 = self._v1_finite = v1
        else:
            ex1, ev1 = self._x1_finite, self._v1_finite
        if i == self._switch:
            self.sim.set_system(self.spec.systems[1])
            self._system_code = 1
            self.events.append({"t_s": t, "type": "switch", "to": self.spec.system_names[1]})
        if i == 0:
            x2, v2, a2, f = self.sim.reset(0.0, 0.0, ex1, ev1)
        else:
            x2, v2, a2, f = self.sim.step(ex1, ev1)
        fy = self.constraint.force(hand.y_m, hand.vy_m_s)
        if self._has_link and self.device.link_lost:
            # A bridge that lost its link renders nothing of what it is sent (its controller
            # ramps by itself): the guard ramps too, and the record shows that ramp, not a step.
            self.guard.abort("link lost", t_s=t)
        fx_cmd, fy_cmd = self.guard.apply(t, x1, v1, f, fy, y_m=hand.y_m, vy_m_s=hand.vy_m_s)
        self.device.write(fx_cmd, fy_cmd)
        phase = self.guard.phase_code or (Phase.AFTER_SWITCH if self._system_code else 0)
        # Kept as plain floats too: the loop's ring row reads them without numpy scalars.
        self.last_row = (
            t,
            x1,
            v1,
            x2,
            v2,
            a2,
            f,
            fx_cmd,
            hand.y_m,
            fy_cmd,
            self.guard.envelope,
            self._system_code,
            phase,
        )
        self.samples[i] = self.last_row
        self.ticks_done = i + 1
        return fx_cmd, fy_cmd

    @property
    def ring_tail(self) -> tuple:
        """The last tick's task fields of a ring row (``RING_DTYPE`` after its common head)."""
        row = self.last_row
        return (row[1], row[3], row[2], row[8], row[6], row[11])

    def ramp_tick(self, i: int) -> tuple[float, float]:
        """Tick ``i`` after the device failed to report the hand: the guard's ramp, written only.

        The guard must already be tripped (its ramp starts from the last commanded force).  The
        hand is not read; the row keeps the last finite hand and block state, with the ramped
        command.  Raises the device's :class:`~motorlab.errors.DeviceError` when it refuses the
        write too.
        """
        t = i * self._dt
        fx_cmd, fy_cmd = self.guard.apply(t, math.nan, math.nan, 0.0, 0.0)
        self.device.write(fx_cmd, fy_cmd)
        row = self.last_row
        self.last_row = (t, self._x1_finite, self._v1_finite, *row[3:7], fx_cmd, row[8],
                         fy_cmd, self.guard.envelope, self._system_code,
                         self.guard.phase_code)  # fmt: skip
        self.samples[i] = self.last_row
        self.ticks_done = i + 1
        return fx_cmd, fy_cmd

    def finish(self, *, aborted: bool = False, paced: bool = False) -> TrialData:
        """Collect the arrays and events (safety events included) once the trial is over."""
        n = self.ticks_done
        events = [{"t_s": 0.0, "type": "start", "system": self.spec.system_names[0]}]
        events += self.events + self.guard.drain_events()
        t_end = (n - 1) * self._dt if n else 0.0
        events.append({"t_s": t_end, "type": "abort" if aborted else "end", "ticks": n})
        events.sort(key=lambda e: (e["t_s"], e["type"] != "start"))
        return TrialData(
            samples=self.samples[:n].copy(),
            timing=self.timing[:n].copy() if paced else empty_timing(0),
            events=events,
            aborted=aborted,
        )


def run_trial(
    spec: TrialSpec,
    device: Device,
    *,
    guard: SafetyGuard,
    constraint: YConstraint,
    method: str = "exact",
) -> TrialData:
    """Run one whole trial as fast as possible (no real-time pacing).

    Devices whose whole trial is known at its start (open-loop simulated participants, whose
    capabilities say ``open_loop``: ``trial_signal`` = (x1, v1) arrays) take the vectorised path; any other device is run
    tick by tick through :class:`TickLoop`.
    """
    guard.reset()
    device.start_trial(spec.info())
    try:
        if device.capabilities.open_loop:
            x1, v1 = device.trial_signal
            data = _run_open_loop(
                spec, {"x_m": x1, "v_m_s": v1}, guard=guard, constraint=constraint, method=method
            )
        else:
            loop = TickLoop(spec, device, guard=guard, constraint=constraint, method=method)
            for i in range(spec.n_ticks):
                loop.tick(i)
            data = loop.finish()
    finally:
        device.end_trial()
    return data


def _run_open_loop(
    spec: TrialSpec, hand: dict, *, guard: SafetyGuard, constraint: YConstraint, method: str
) -> TrialData:
    """The vectorised twin of :class:`TickLoop` for a hand that does not react to force."""
    n = spec.n_ticks
    x1 = np.asarray(hand["x_m"], float)[:n]
    v1 = np.asarray(hand["v_m_s"], float)[:n]
    y = np.asarray(hand.get("y_m", np.zeros(n)), float)[:n]
    vy = np.asarray(hand.get("vy_m_s", np.zeros(n)), float)[:n]
    if x1.shape[0] != n:
        raise ValueError(f"device gave {x1.shape[0]} ticks for a {n}-tick trial")
    segments = [(0, spec.systems[0])]
    if spec.switch_tick is not None:
        segments.append((spec.switch_tick, spec.systems[1]))
    # As in TickLoop, the engine never sees a non-finite hand (the guard trips on it): it keeps
    # the last finite input, or the centre at rest before the first.
    finite = np.isfinite(x1) & np.isfinite(v1)
    if finite.all():
        ex1, ev1 = x1, v1
    else:
        last = np.maximum.accumulate(np.where(finite, np.arange(n), -1))
        ex1 = np.where(last >= 0, x1[np.maximum(last, 0)], 0.0)
        ev1 = np.where(last >= 0, v1[np.maximum(last, 0)], 0.0)
    result = simulate(segments, ex1, ev1, spec.rate_hz, method=method)
    t = np.arange(n) / spec.rate_hz
    c = constraint
    fy = -(c.linear_n_per_m + c.cubic_n_per_m3 * y * y) * y - c.damping_n_s_per_m * vy
    samples = np.empty(n, dtype=SAMPLE_DTYPE)
    samples["t_s"] = t
    samples["x1_m"], samples["v1_m_s"] = x1, v1
    samples["x2_m"], samples["v2_m_s"] = result.x2, result.v2
    samples["a2_m_s2"], samples["force_n"] = result.a2, result.force
    samples["y_m"] = y
    system = np.zeros(n, dtype=np.uint8)
    if spec.switch_tick is not None:
        system[spec.switch_tick :] = 1
    samples["system"] = system
    # The guard over the whole trial: the arrays where no limit engages, its per-tick apply on
    # every other tick, bit for bit the result of apply on every tick.
    spec.declare_envelope(guard)
    fx_cmd, fy_cmd, envelope, codes = guard.apply_arrays(t, x1, v1, result.force, fy, y, vy)
    phase = np.where(codes != 0, codes, system)
    samples["force_cmd_n"], samples["force_y_n"], samples["phase"] = fx_cmd, fy_cmd, phase
    samples["envelope"] = envelope
    events = [{"t_s": 0.0, "type": "start", "system": spec.system_names[0]}]
    if spec.switch_tick is not None:
        events.append(
            {"t_s": float(t[spec.switch_tick]), "type": "switch", "to": spec.system_names[1]}
        )
    events += guard.drain_events()
    events.append({"t_s": float(t[-1]) if n else 0.0, "type": "end", "ticks": n})
    events.sort(key=lambda e: (e["t_s"], e["type"] != "start"))
    return TrialData(samples=samples, timing=empty_timing(0), events=events)
