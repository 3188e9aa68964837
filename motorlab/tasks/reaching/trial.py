"""One live reach, tick by tick: read the hand, place the cursor, render the field, keep time.

:class:`ReachTickLoop` is the reaching twin of :class:`~motorlab.session.trial.TickLoop`: the
real-time loop (:func:`~motorlab.session.rtloop.run_paced_trial`) drives either, through the
same safety guard, stop flag, watchdog and ramp.  Per tick it reads the hand (x, y and their
velocities in the task plane), computes the cursor (the hand; rotated about the start; or
clamped onto the line to the target), the field the trial renders (a viscous field ``F = B v``
or a channel ``-(k d + b d_dot) n``, the formulas of :mod:`motorlab.tasks.reaching.engine` in plain
float arithmetic), passes it through the guard and commands it.

A trial's timeline, driven by the hand:

1. **hold** (``ReachPhase.HOLD``): the hand must stay within the start circle for ``hold_s``
   without a break; then the target appears, and after ``go_delay_s`` more in the start the go
   cue is given.  Leaving the start before the go cue starts the hold again (and hides the
   target).  No field acts while holding: the hand may come back from the last target freely.
2. **movement** (``ReachPhase.MOVEMENT``) from the go cue: state ``GO`` until the hand leaves
   the start circle, then ``MOVING``, ``IN_TARGET`` while the cursor is inside the target
   circle, ``TIMEOUT`` once ``max_movement_s`` have passed outside it.  The field acts, faded
   in by the guard's envelope over its ``ramp_up_ticks`` from the go cue (a channel acting
   on a hand resting off the line does not switch on as a step).
3. **end**: once the cursor has stayed in the target for :data:`END_HOLD_S`, or at the time-
   out, the guard's envelope fades the field out to exactly zero over its ``ramp_ticks`` (the
   same ramp as every other end of a trial), and the trial ends.

A hand that never holds still in the start within ``max_wait_s`` ends the trial without a go
cue (event ``no_start``): the session drops it.  Nothing here allocates arrays per tick or
touches a file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from motorlab.devices.base import Device, TrialInfo
from motorlab.recording.model import empty_timing
from motorlab.session.safety import SafetyGuard
from motorlab.session.trial import TrialData
from motorlab.tasks.reaching.layout import ReachPhase, ReachState, empty_reach_samples
from motorlab.tasks.reaching.schedule import ReachTrial

#: The cursor must stay this long inside the target for the reach to count as finished, s.
END_HOLD_S = 0.1
#: How long a trial waits for the hand to hold still in the start before it gives up, s.
MAX_WAIT_S = 30.0
#: The session label of every reaching session (``ses-reach``) and its trial files' kind.
SESSION = "reach"
KIND = "reach"

_INF = math.inf


@dataclass(frozen=True)
class ReachTrialSpec:
    """Everything the loop needs for one live reach (picklable: it goes to the loop process).

    ``start_m`` and ``target_m`` are positions in the task plane, m; ``go_delay_s`` is this
    trial's delay from target onset to the go cue (drawn per trial by the session).
    """

    participant: str
    run: int
    trial: ReachTrial
    start_m: tuple[float, float]
    target_m: tuple[float, float]
    rate_hz: float
    hold_s: float
    go_delay_s: float
    max_movement_s: float
    start_radius_m: float
    target_radius_m: float
    max_wait_s: float = MAX_WAIT_S
    end_hold_s: float = END_HOLD_S
    kind: str = KIND
    seating: str = SESSION
    extra: dict = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        """The longest the trial can last (the end ramp aside), s."""
        return (
            self.max_wait_s + self.hold_s + self.go_delay_s + self.max_movement_s + self.end_hold_s
        )

    @property
    def n_ticks(self) -> int:
        """Rows preallocated: the longest trial plus a ramp of up to 0.1 s."""
        return math.ceil(round((self.duration_s + 0.1) * self.rate_hz, 6)) + 2

    def info(self) -> TrialInfo:
        return TrialInfo.of(self, extra={"task": "reaching", "rendered": self.trial.rendered})

    def make_loop(
        self, device: Device, *, guard: SafetyGuard, constraint=None, method: str = "exact"
    ) -> ReachTickLoop:
        """This reach's :class:`ReachTickLoop` (:class:`~motorlab.session.rtloop.LoopTrial`):
        the plane is the task, so there is no y-axis ``constraint``, and no engine to
        integrate (``method``)."""
        return ReachTickLoop(self, device, guard=guard)


def trial_geometry(spec: ReachTrialSpec) -> dict:
    """The per-trial constants of the cursor and the field, as plain floats.

    Keys: ``cursor`` (``hand``, ``rotation`` or ``clamp``), ``cos``/``sin`` of the rotation,
    ``u`` and ``n`` (unit vectors along and across the line start -> target, ``n`` to the left),
    ``field`` (``none``, ``viscous`` or ``channel``), ``B`` (2x2, N s/m), ``k`` and ``b`` (the
    channel's walls).
    """
    t = spec.trial
    sx, sy = spec.start_m
    dx, dy = spec.target_m[0] - sx, spec.target_m[1] - sy
    length = math.hypot(dx, dy)
    if not length > 0.0:
        raise ValueError("target_m: expected a target away from the start")
    ux, uy = dx / length, dy / length
    g = {"cursor": "hand", "cos": 1.0, "sin": 0.0, "u": (ux, uy), "n": (-uy, ux),
         "field": "none", "B": ((0.0, 0.0), (0.0, 0.0)), "k": 0.0, "b": 0.0}  # fmt: skip
    rendered = t.rendered
    if rendered == "rotation":
        a = math.radians(float(t.perturbation.angle_deg or 0.0))
        g.update(cursor="rotation", cos=math.cos(a), sin=math.sin(a))
    elif rendered == "clamp":
        g["cursor"] = "clamp"
    elif rendered == "curl":
        b = t.perturbation.B_n_s_per_m
        g.update(field="viscous", B=((float(b[0][0]), float(b[0][1])),
                                     (float(b[1][0]), float(b[1][1]))))  # fmt: skip
    elif rendered == "channel":
        g.update(field="channel", k=float(t.channel.stiffness_n_per_m),
                 b=float(t.channel.damping_n_s_per_m))  # fmt: skip
    return g


class ReachTickLoop:
    """The per-tick work of one live reach (see the module docstring); same interface as
    :class:`~motorlab.session.trial.TickLoop`: :meth:`tick`, :meth:`ramp_tick`, :meth:`finish`,
    ``samples``, ``timing``, ``ticks_done``, ``ring_tail`` and ``done``."""

    def __init__(self, spec: ReachTrialSpec, device: Device, *, guard: SafetyGuard) -> None:
        self.spec = spec
        self.device = device
        self.guard = guard
        n = spec.n_ticks
        self.samples = empty_reach_samples(n)
        self.timing = empty_timing(n)
        self.ticks_done = 0
        self.done = False
        self.events: list[dict] = []
        self._dt = 1.0 / spec.rate_hz
        g = trial_geometry(spec)
        self._cursor_mode = g["cursor"]
        self._cos, self._sin = g["cos"], g["sin"]
        self._ux, self._uy = g["u"]
        self._nx, self._ny = g["n"]
        self._field = g["field"]
        (self._b00, self._b01), (self._b10, self._b11) = g["B"]
        self._k, self._b = g["k"], g["b"]
        self._sx, self._sy = (float(v) for v in spec.start_m)
        self._tx, self._ty = (float(v) for v in spec.target_m)
        self._r_start = float(spec.start_radius_m)
        self._r_target = float(spec.target_radius_m)
        rate = spec.rate_hz
        self._hold_ticks = max(1, round(spec.hold_s * rate))
        self._delay_ticks = round(spec.go_delay_s * rate)
        self._wait_ticks = round(spec.max_wait_s * rate)
        self._move_ticks = round(spec.max_movement_s * rate)
        self._end_hold_ticks = max(1, round(spec.end_hold_s * rate))
        self._held = 0  # ticks in the start without a break (hold phase)
        self._go = -1  # tick of the go cue
        self._left = False
        self._in_target = 0  # ticks in the target without a break
        self._end = -1  # tick at which the end ramp started
        # The field fades in from the go cue and out from the end (the guard's envelope).
        guard.schedule(onset_tick=None)
        self._finite = (self._sx, self._sy, 0.0, 0.0)
        self._shown = False
        #: (x, y, cursor_x, cursor_y, fy_cmd, state, target shown) of the last tick, for the ring.
        self.ring_tail: tuple = (self._sx, self._sy, self._sx, self._sy, 0.0, 0, 0)

    # -- one tick ---------------------------------------------------------------------------

    def _cursor(self, x: float, y: float) -> tuple[float, float]:
        rx, ry = x - self._sx, y - self._sy
        mode = self._cursor_mode
        if mode == "rotation":
            c, s = self._cos, self._sin
            return self._sx + c * rx - s * ry, self._sy + s * rx + c * ry
        if mode == "clamp":
            d = math.hypot(rx, ry)
            return self._sx + d * self._ux, self._sy + d * self._uy
        return x, y

    def _field_force(self, x: float, y: float, vx: float, vy: float) -> tuple[float, float]:
        kind = self._field
        if kind == "viscous":
            return self._b00 * vx + self._b01 * vy, self._b10 * vx + self._b11 * vy
        if kind == "channel":
            nx, ny = self._nx, self._ny
            d = (x - self._sx) * nx + (y - self._sy) * ny
            d_dot = vx * nx + vy * ny
            f = -(self._k * d + self._b * d_dot)
            return f * nx, f * ny
        return 0.0, 0.0

    def tick(self, i: int) -> tuple[float, float]:
        """Run tick ``i`` and return the commanded (fx, fy) in N."""
        t = i * self._dt
        hand = self.device.read(t)
        x, y, vx, vy = hand.x_m, hand.y_m, hand.v_m_s, hand.vy_m_s
        if -_INF < x < _INF and -_INF < y < _INF and -_INF < vx < _INF and -_INF < vy < _INF:
            self._finite = (x, y, vx, vy)
            ex, ey, evx, evy = x, y, vx, vy
        else:
            ex, ey, evx, evy = self._finite  # the guard trips on the raw values below
        cx, cy = self._cursor(ex, ey)
        from_start = math.hypot(ex - self._sx, ey - self._sy)
        in_target = math.hypot(cx - self._tx, cy - self._ty) <= self._r_target

        phase = ReachPhase.HOLD
        state = ReachState.WAITING
        field_x = field_y = 0.0
        go = self._go
        if go < 0:
            # Hold: count ticks in the start without a break, then target, then go cue.
            if from_start <= self._r_start:
                self._held += 1
            else:
                if self._shown:
                    self.events.append({"t_s": t, "type": "hold_broken"})
                self._held = 0
                self._shown = False
            if self._held >= self._hold_ticks and not self._shown:
                self._shown = True
                self.events.append({"t_s": t, "type": "target",
                                    "target_m": [self._tx, self._ty]})  # fmt: skip
            if self._held >= self._hold_ticks + self._delay_ticks:
                go = self._go = i
                self.guard.fade_in(t)
                self.events.append({"t_s": t, "type": "go", "target_m": [self._tx, self._ty]})
            elif i >= self._wait_ticks + self._hold_ticks + self._delay_ticks:
                self.events.append({"t_s": t, "type": "no_start"})
                self._start_end(i, t)
        if go >= 0:
            phase = ReachPhase.MOVEMENT
            if not self._left and from_start > self._r_start:
                self._left = True
            field_x, field_y = self._field_force(ex, ey, evx, evy)
            if self._left and in_target:
                state = ReachState.IN_TARGET
            elif i - go > self._move_ticks:
                state = ReachState.TIMEOUT  # a hand that never left the start times out too
            elif not self._left:
                state = ReachState.GO
            else:
                state = ReachState.MOVING
            if self._end < 0:
                self._in_target = self._in_target + 1 if (self._left and in_target) else 0
                if self._in_target >= self._end_hold_ticks:
                    self.events.append({"t_s": t, "type": "reached",
                                        "movement_s": (i - go) * self._dt})  # fmt: skip
                    self._start_end(i, t)
                elif state == ReachState.TIMEOUT:
                    self.events.append({"t_s": t, "type": "timeout"})
                    self._start_end(i, t)

        guard = self.guard
        fx, fy = guard.apply(t, x, vx, field_x, field_y, y_m=y, vy_m_s=vy)
        self.device.write(fx, fy)
        if self._end >= 0 and guard.faded_out:
            self.done = True  # the trial's own end: the field faded out to exactly zero
        if guard.phase_code:
            phase = ReachPhase.RAMP_DOWN
        self.samples[i] = (t, ex, ey, evx, evy, cx, cy, fx, fy, field_x, field_y,
                           guard.envelope, phase, state)  # fmt: skip
        self.ring_tail = (ex, ey, cx, cy, fy, int(state), 1 if self._shown or go >= 0 else 0)
        self.ticks_done = i + 1
        return fx, fy

    def _start_end(self, i: int, t: float) -> None:
        if self._end < 0:
            self._end = i
            self.guard.fade_out(t)

    def ramp_tick(self, i: int) -> tuple[float, float]:
        """Tick ``i`` after the device failed to report the hand: the guard's ramp, written only
        (see :meth:`motorlab.session.trial.TickLoop.ramp_tick`)."""
        t = i * self._dt
        fx, fy = self.guard.apply(t, math.nan, math.nan, 0.0, 0.0)
        self.device.write(fx, fy)
        ex, ey, evx, evy = self._finite
        prev = self.samples[i - 1] if i else self.samples[0]
        self.samples[i] = (t, ex, ey, evx, evy, prev["cursor_x_m"], prev["cursor_y_m"], fx, fy,
                           0.0, 0.0, self.guard.envelope, ReachPhase.RAMP_DOWN,
                           prev["state"])  # fmt: skip
        self.ticks_done = i + 1
        return fx, fy

    def finish(self, *, aborted: bool = False, paced: bool = False) -> TrialData:
        """Collect the arrays and events (safety events included) once the trial is over."""
        n = self.ticks_done
        events = [{"t_s": 0.0, "type": "start"}, *self.events, *self.guard.drain_events()]
        t_end = (n - 1) * self._dt if n else 0.0
        end = {"t_s": t_end, "type": "abort" if aborted else "end", "ticks": n}
        reached = next((e for e in self.events if e["type"] == "reached"), None)
        if reached is not None and not aborted:
            end["in_target_s"] = reached["t_s"]
            end["movement_s"] = reached["movement_s"]
        events.append(end)
        events.sort(key=lambda e: (e["t_s"], e["type"] != "start"))
        return TrialData(
            samples=self.samples[:n].copy(),
            timing=self.timing[:n].copy() if paced else empty_timing(0),
            events=events,
            aborted=aborted,
        )


def went(data: TrialData) -> bool:
    """Whether a finished trial had its go cue (a trial without one is dropped)."""
    return any(e["type"] == "go" for e in data.events)


def movement_time_s(samples: np.ndarray, rate_hz: float) -> float:
    """Go cue to the first tick with the cursor in the target, s (NaN when never reached)."""
    phase = samples["phase"]
    go = np.flatnonzero(phase == ReachPhase.MOVEMENT)
    inside = np.flatnonzero(samples["state"] == ReachState.IN_TARGET)
    if not go.size or not inside.size:
        return math.nan
    return float(inside[0] - go[0]) / rate_hz
