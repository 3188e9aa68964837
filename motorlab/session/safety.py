"""Safety limits applied to every force the real-time loop commands.

:class:`SafetyGuard` sits between the engine and the device.  Every tick it

1. checks the hand against the workspace and velocity limits and the force for non-finite
   values;
2. scales the requested force by the trial's *envelope*, the 0..1 fade factor that rises over
   ``ramp_up_s`` from the task's onset and falls to exactly zero over :attr:`ramp_ticks` (the
   ticks of the ramp after a trip) at the trial's normal end (:meth:`SafetyGuard.fade_in`, :meth:`SafetyGuard.fade_out`,
   :meth:`SafetyGuard.schedule`);
3. saturates it at ``force_limit_n``;
4. bounds its change from the last commanded force to ``max_force_rate_n_per_s / rate_hz`` per
   tick (the one rule no task can forget: a larger step is slewed, never jumped, and logged),
   except on a tick the trial declared with :meth:`SafetyGuard.allow_step` (the catch switch of
   the resonance task, the paradigm's own step), which is logged too;

and, once anything trips (a limit, a non-finite value, an operator abort, a missed-deadline
watchdog), ramps the commanded force linearly from its last commanded value to exactly zero
over :attr:`SafetyGuard.ramp_ticks` and then holds zero until :meth:`SafetyGuard.reset`.  That
ramp obeys the step bound by construction: it lasts at least ``ramp_down_s`` and at least
``force_limit_n / max_force_rate_n_per_s`` (never more than 100 ms; the protocol loader refuses
limits that would need more).

The per-tick methods (:meth:`~SafetyGuard.apply`, :meth:`~SafetyGuard.watchdog`) use plain float
arithmetic only: no numpy, no logging, no exceptions, no allocation beyond CPython's own floats.
Events go into a small preallocated queue that the loop drains between ticks or at trial end.

A simulated trial whose hand does not react to the force knows every tick's input before its
first tick; :meth:`SafetyGuard.apply_arrays` takes the whole trial at once.  It does over the
arrays only what a tick does when no limit engages (the envelope and the product with it), and
hands every other tick (a limit, a non-finite value, saturation, a slewed or declared step, and
every tick after a trip) to :meth:`~SafetyGuard.apply` itself, so its result, events and final
state are those of calling :meth:`~SafetyGuard.apply` tick by tick (:meth:`~SafetyGuard.apply_each`),
bit for bit.  Live loops call :meth:`~SafetyGuard.apply` only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from motorlab.errors import ProtocolError
from motorlab.limits import DEFAULT_MAX_FORCE_RATE_N_PER_S, MAX_RAMP_DOWN_S, MAX_RAMP_UP_S
from motorlab.session.safety_arrays import WholeTrialGuard

#: ``phase_code`` while forces pass through (saturated).
PHASE_NORMAL = 0
#: ``phase_code`` once tripped: ramping down, then holding zero force.
PHASE_SAFE = 2

# Envelope onsets: none declared (the envelope is 1), and declared but not yet given.
_NO_ONSET = -(1 << 62)
_PENDING_ONSET = 1 << 62

# Scaling a vector back onto the limit can land one rounding step above it; shrink the scale by
# a few ulps so the returned norm is never above the limit.
_NORM_SHRINK = 1.0 - 8.0 * 2.0**-52

@dataclass(frozen=True)
class SafetySettings:
    """Safety limits (the protocol's ``safety`` section has the same fields).

    Attributes
    ----------
    force_limit_n : float
        Largest force magnitude ever commanded, N (applies to the (fx, fy) vector).
    workspace_limit_m : float
        Largest |x| and |y| of the hand before the guard trips, m.
    velocity_limit_m_s : float
        Largest |v| and |vy| of the hand before the guard trips, m/s.
    ramp_down_s : float
        Duration of the linear ramp to zero after a trip, and of the fade-out of the task's
        force at a trial's normal end, s (at most 0.1).
    watchdog_period_s : float
        A tick period longer than this trips the watchdog, s.
    ramp_up_s : float
        Duration of the fade-in of the task's force from its onset (a trial's first tick, a
        reach's go cue), s (at most 2).
    max_force_rate_n_per_s : float
        Largest change of the commanded force, N/s: per tick at most this over the loop rate
        (vector norm of the change), except on a tick the trial declares as a step.
    """

    force_limit_n: float = 10.0
    workspace_limit_m: float = 0.15
    velocity_limit_m_s: float = 2.0
    ramp_down_s: float = 0.05
    watchdog_period_s: float = 0.02
    ramp_up_s: float = 0.1
    max_force_rate_n_per_s: float = DEFAULT_MAX_FORCE_RATE_N_PER_S


def _positive(settings: object, field: str, default: float | None = None) -> float:
    try:
        value = float(
            getattr(settings, field) if default is None else getattr(settings, field, default)
        )
    except (AttributeError, TypeError, ValueError) as exc:
        raise ProtocolError(
            f"safety.{field}: expected a positive number, found {getattr(settings, field, None)!r}"
        ) from exc
    if not (math.isfinite(value) and value > 0.0):
        raise ProtocolError(f"safety.{field}: expected a positive finite number, found {value!r}")
    return value


class SafetyGuard(WholeTrialGuard):
    """Force envelope, saturation, step bound, limit checks and a latched ramp-down to zero.

    Parameters
    ----------
    settings : SafetySettings or any object with the same attributes
        The limits.  ``ramp_down_s`` must be at most 0.1 s.  An object without ``ramp_up_s``
        or ``max_force_rate_n_per_s`` gets the :class:`SafetySettings` defaults.
    rate_hz : float
        The loop rate, Hz; the ramp lasts :attr:`ramp_ticks` ticks, the last of which commands
        exactly zero.
    event_capacity : int
        Size of the preallocated event queue.  A trial logs at most a few events (the first
        saturation, the first slewed step, the declared step, the trip); events beyond the
        capacity are counted in ``events_dropped``.

    Notes
    -----
    The guard trips on the first of: |x| or |y| above ``workspace_limit_m``; |v| or |vy| above
    ``velocity_limit_m_s``; a non-finite hand state or force (the non-finite value is never
    passed on); :meth:`abort`; :meth:`watchdog` with a period above ``watchdog_period_s``.  Only
    the first cause is logged; later ones are counted in ``extra_trips``.

    Without :meth:`schedule` or :meth:`fade_in` the envelope is 1 (forces pass, bounded in size
    and step); a trial loop declares its envelope once its guard is reset.  The envelope of the
    last tick is :attr:`envelope`: trial loops record it.
    """

    def __init__(self, settings: object, rate_hz: float, *, event_capacity: int = 16) -> None:
        self.force_limit_n = _positive(settings, "force_limit_n")
        self.workspace_limit_m = _positive(settings, "workspace_limit_m")
        self.velocity_limit_m_s = _positive(settings, "velocity_limit_m_s")
        self.ramp_down_s = _positive(settings, "ramp_down_s")
        self.watchdog_period_s = _positive(settings, "watchdog_period_s")
        self.ramp_up_s = _positive(settings, "ramp_up_s", SafetySettings.ramp_up_s)
        self.max_force_rate_n_per_s = _positive(
            settings, "max_force_rate_n_per_s", SafetySettings.max_force_rate_n_per_s
        )
        if self.ramp_down_s > MAX_RAMP_DOWN_S:
            raise ProtocolError(
                f"safety.ramp_down_s: expected at most {MAX_RAMP_DOWN_S} s (force must reach zero "
                f"within 100 ms), found {self.ramp_down_s} s"
            )
        if self.ramp_up_s > MAX_RAMP_UP_S:
            raise ProtocolError(
                f"safety.ramp_up_s: expected at most {MAX_RAMP_UP_S:g} s, found {self.ramp_up_s} s"
            )
        rate_hz = float(rate_hz)
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ProtocolError(f"rate_hz: expected a positive finite number, found {rate_hz!r}")
        self.rate_hz = rate_hz
        #: The largest change of the commanded force from one tick to the next, N.
        self.max_step_n = self.max_force_rate_n_per_s / rate_hz
        # round() first so that 0.05 s * 500 Hz = 25.000000000000004 does not become 26 ticks.
        down = max(1, math.ceil(round(self.ramp_down_s * rate_hz, 9)))
        # The ramp from the force limit may not step more than max_step_n either; it stays
        # within 100 ms (the loader refuses limits that need longer; device check's own
        # settings are capped here).
        need = math.ceil(round(self.force_limit_n / self.max_step_n, 9))
        cap = max(down, math.ceil(round(MAX_RAMP_DOWN_S * rate_hz, 9)))
        #: Ticks of the ramp to zero after a trip and of the fade-out at a trial's normal end.
        self.ramp_ticks = max(down, min(need, cap))
        #: Ticks of the fade-in from a task's onset (``ramp_up_s``, or longer when the force
        #: limit needs it to keep the step bound).
        self.ramp_up_ticks = max(1, math.ceil(round(self.ramp_up_s * rate_hz, 9)), need)
        if event_capacity < 1:
            raise ProtocolError(f"event_capacity: expected at least 1, found {event_capacity}")
        self._capacity = int(event_capacity)
        self._ev_t = [0.0] * self._capacity
        self._ev_type = [""] * self._capacity
        self._ev_reason = [""] * self._capacity
        self._ev_value = [0.0] * self._capacity
        self._ev_count = 0
        self.events_dropped = 0
        self.reset()

    # -- state ------------------------------------------------------------------------------

    def reset(self) -> None:
        """Clear the trip, the envelope and the counters for the next trial (undrained events
        stay).  The last command is zero again: a trial starts from no force."""
        self.tripped = False
        self.ramping = False
        self.phase_code = PHASE_NORMAL
        self.trip_type = ""
        self.trip_reason = ""
        self.trip_t_s = math.nan
        self.extra_trips = 0
        self.saturated_ticks = 0
        self.slewed_ticks = 0
        self._saturation_logged = False
        self._slew_logged = False
        self._ramp_k = 0
        self._ramp_n = self.ramp_ticks
        self._ramp_fx = 0.0
        self._ramp_fy = 0.0
        self._ramp_env = 1.0
        self._slew_fx = 0.0  # the saturated request after the slew, before the envelope
        self._slew_fy = 0.0
        self._last_fx = 0.0
        self._last_fy = 0.0
        self._last_t_s = 0.0
        self._onset = _NO_ONSET  # tick the fade-in starts at
        self._end = -1  # tick at which the fade-out reaches zero; -1: none declared
        self._step_tick = -1  # the one tick declared as a step (the catch switch)
        self._step_reason = ""
        self.envelope = 1.0

    @property
    def last_command(self) -> tuple[float, float]:
        """The force the last :meth:`apply` returned, N."""
        return (self._last_fx, self._last_fy)

    def _tick_of(self, t_s: float | None) -> int:
        t = self._last_t_s if t_s is None else t_s
        return round(t * self.rate_hz) if -math.inf < t < math.inf else 0

    # -- the trial's envelope and its declared step ------------------------------------------

    def schedule(self, *, onset_tick: int | None = 0, end_tick: int | None = None) -> None:
        """Declare the envelope of a trial (call after :meth:`reset`, before its first tick).

        The envelope is 0 up to ``onset_tick`` (``None``: until :meth:`fade_in`), rises
        linearly over :attr:`ramp_up_ticks`, and, with ``end_tick``, falls linearly over
        :attr:`ramp_ticks` to exactly 0 at ``end_tick`` (a trial's last tick).
        """
        self._onset = _PENDING_ONSET if onset_tick is None else int(onset_tick)
        self._end = -1 if end_tick is None else int(end_tick)
        self.envelope = self.envelope_at(0)

    def fade_in(self, t_s: float | None = None) -> None:
        """Start the envelope's rise at this tick (0 here, 1 after :attr:`ramp_up_ticks`).

        For an onset known only during the trial (a reach's go cue); no-op once the rise was
        given or when no envelope was declared.
        """
        if self._onset == _PENDING_ONSET:
            self._onset = self._tick_of(t_s)

    def fade_out(self, t_s: float | None = None) -> None:
        """Start the envelope's fall at this tick: exactly 0 :attr:`ramp_ticks` - 1 ticks on.

        For an end known only during the trial (a reach in its target, or timed out); no-op
        when a fall is already declared.
        """
        if self._end < 0:
            self._end = self._tick_of(t_s) + self.ramp_ticks - 1

    @property
    def faded_out(self) -> bool:
        """True once a declared fade-out has reached zero (a trial may end here)."""
        return self._end >= 0 and self._tick_of(None) >= self._end

    def allow_step(self, reason: str, t_s: float) -> None:
        """Let the force step freely on the tick at ``t_s`` only (logged as a ``step`` event).

        For the paradigm's own step (the catch switch of the resonance task): the trial
        declares it for that one tick; every other tick keeps the step bound.
        """
        self._step_tick = self._tick_of(t_s)
        self._step_reason = reason

    def envelope_at(self, tick: int) -> float:
        """The envelope (0..1) declared for ``tick``."""
        env = 1.0
        k = tick - self._onset
        if k < self.ramp_up_ticks:
            env = k / self.ramp_up_ticks if k > 0 else 0.0
        end = self._end
        if end >= 0:
            left = end - tick
            if left < self.ramp_ticks:
                down = left / self.ramp_ticks if left > 0 else 0.0
                if down < env:
                    env = down
        return env

    # -- per tick ---------------------------------------------------------------------------

    def apply(
        self,
        t_s: float,
        x_m: float,
        v_m_s: float,
        fx_n: float,
        fy_n: float = 0.0,
        *,
        y_m: float = 0.0,
        vy_m_s: float = 0.0,
    ) -> tuple[float, float]:
        """Check the hand, fade, saturate and bound the force; return the force to command, N.

        Parameters
        ----------
        t_s : float
            Time of this tick, s (stamps events; ``round(t_s * rate_hz)`` is the tick index
            of the envelope and of a declared step).
        x_m, v_m_s : float
            Hand position (m) and velocity (m/s) along the task axis.
        fx_n, fy_n : float
            Requested force, N.
        y_m, vy_m_s : float
            Hand position and velocity across the task axis (checked against the same limits).

        Returns
        -------
        (fx_cmd, fy_cmd) : tuple of float
            The force to command, N: never above ``force_limit_n`` in magnitude (vector norm,
            hence also per component), never NaN or infinite, and never more than
            :attr:`max_step_n` from the last command (vector norm of the change) but on a
            declared step and on the ramp after a trip (bounded by construction).
        """
        self._last_t_s = t_s
        tick = round(t_s * self.rate_hz) if -math.inf < t_s < math.inf else 0
        if not self.tripped:
            ws = self.workspace_limit_m
            vl = self.velocity_limit_m_s
            inf = math.inf
            # Chained comparisons are False for NaN, so a NaN anywhere trips as well.
            if not (
                -ws <= x_m <= ws
                and -ws <= y_m <= ws
                and -vl <= v_m_s <= vl
                and -vl <= vy_m_s <= vl
                and -inf < fx_n < inf
                and -inf < fy_n < inf
            ):
                self._trip_on_input(x_m, v_m_s, fx_n, fy_n, y_m, vy_m_s)
        if self.tripped:
            return self._ramp_step()

        lim = self.force_limit_n
        fx = fx_n
        fy = fy_n
        big = abs(fx) if abs(fx) > abs(fy) else abs(fy)
        if big > lim:
            # Scale the larger component onto the limit first (keeps the direction, and the
            # norm below can no longer overflow), then the vector onto the limit circle.
            scale = lim / big
            fx *= scale
            fy *= scale
        norm = math.hypot(fx, fy)
        if norm > lim or big > lim:
            if norm > lim:
                scale = lim / norm * _NORM_SHRINK
                fx *= scale
                fy *= scale
            self.saturated_ticks += 1
            if not self._saturation_logged:
                self._saturation_logged = True
                self._push_event(t_s, "saturation", "force limit", math.hypot(fx_n, fy_n))
        # The command is env * s, s the saturated request slewed by at most `allowed`:
        #   |env s - env' s'| <= env |s - s'| + |env - env'| |s'| <= allowed + |env - env'| |s'|,
        # so allowed = max_step_n - |env - env'| |s'| bounds every step of the command, fades
        # included (|env - env'| |s'| <= force_limit_n / fade ticks <= max_step_n), and the
        # envelope's zero is an exact zero.
        env = self.envelope_at(tick)
        sx = self._slew_fx
        sy = self._slew_fy
        allowed = self.max_step_n - abs(env - self.envelope) * math.hypot(sx, sy)
        self.envelope = env
        dx = fx - sx
        dy = fy - sy
        step = math.hypot(dx, dy)
        if step > allowed:
            if tick == self._step_tick:
                self._push_event(t_s, "step", self._step_reason, math.hypot(
                    env * fx - self._last_fx, env * fy - self._last_fy))  # fmt: skip
            else:
                # Slew: move towards the request by the largest step allowed (both ends lie in
                # the limit circle, so every point between does too).
                scale = (allowed / step * _NORM_SHRINK) if allowed > 0.0 else 0.0
                fx = sx + dx * scale
                fy = sy + dy * scale
                if step > self.max_step_n:
                    # The task asked for more than the bound (not only a fade's share of it).
                    self.slewed_ticks += 1
                    if not self._slew_logged:
                        self._slew_logged = True
                        self._push_event(
                            t_s, "slew", "force step above max_force_rate_n_per_s", step
                        )
        self._slew_fx = fx
        self._slew_fy = fy
        fx *= env
        fy *= env
        self._last_fx = fx
        self._last_fy = fy
        return (fx, fy)

    def watchdog(self, period_s: float, t_s: float | None = None) -> bool:
        """Report the measured period of the tick that just ended, s; trip if it was too long.

        Returns True when the guard is (now) tripped.  A NaN period also trips.
        """
        if not period_s <= self.watchdog_period_s:
            self._trip(
                "watchdog",
                "tick period above watchdog_period_s",
                period_s,
                self._last_t_s if t_s is None else t_s,
            )
        return self.tripped

    def abort(self, reason: str = "operator abort", t_s: float | None = None) -> None:
        """Trip the guard on behalf of the participant or the operator (starts the ramp)."""
        self._trip("abort", reason, math.nan, self._last_t_s if t_s is None else t_s)

    # -- internals --------------------------------------------------------------------------

    def _trip_on_input(
        self, x_m: float, v_m_s: float, fx_n: float, fy_n: float, y_m: float, vy_m_s: float
    ) -> None:
        # Off the normal path: name the first limit that failed, in order of importance.
        ws = self.workspace_limit_m
        vl = self.velocity_limit_m_s
        for reason, value, ok in (
            ("nonfinite state", x_m, math.isfinite(x_m)),
            ("nonfinite state", y_m, math.isfinite(y_m)),
            ("nonfinite state", v_m_s, math.isfinite(v_m_s)),
            ("nonfinite state", vy_m_s, math.isfinite(vy_m_s)),
            ("workspace x", x_m, abs(x_m) <= ws),
            ("workspace y", y_m, abs(y_m) <= ws),
            ("velocity x", v_m_s, abs(v_m_s) <= vl),
            ("velocity y", vy_m_s, abs(vy_m_s) <= vl),
            ("nonfinite force", fx_n, math.isfinite(fx_n)),
            ("nonfinite force", fy_n, math.isfinite(fy_n)),
        ):
            if not ok:
                self._trip("safety", reason, value)
                return

    def _trip(self, kind: str, reason: str, value: float, t_s: float | None = None) -> None:
        if self.tripped:
            self.extra_trips += 1
            return
        t = self._last_t_s if t_s is None else t_s
        self.tripped = True
        self.ramping = True
        self.phase_code = PHASE_SAFE
        self.trip_type = kind
        self.trip_reason = reason
        self.trip_t_s = t
        self._ramp_k = 0
        n = self.ramp_ticks
        if self._end >= 0:
            # Tripped during (or just before) the normal end's fade-out: reach zero by its
            # end, not later (the trial's ticks end there).  The force is already down to the
            # envelope's share of the limit, so the step stays within max_step_n.
            n = max(1, min(n, self._end - self._tick_of(t) + 1))
        self._ramp_n = n
        self._ramp_fx = self._last_fx
        self._ramp_fy = self._last_fy
        self._ramp_env = self.envelope
        self._push_event(t, kind, reason, value)

    def _ramp_step(self) -> tuple[float, float]:
        k = self._ramp_k + 1
        self._ramp_k = k
        n = self._ramp_n
        if k >= n:
            self.ramping = False
            fx = 0.0
            fy = 0.0
            self.envelope = 0.0
        else:
            frac = 1.0 - k / n
            fx = self._ramp_fx * frac
            fy = self._ramp_fy * frac
            self.envelope = self._ramp_env * frac  # the recorded envelope falls with the ramp
        self._last_fx = fx
        self._last_fy = fy
        return (fx, fy)

    def _push_event(self, t_s: float, kind: str, reason: str, value: float) -> None:
        i = self._ev_count
        if i >= self._capacity:
            self.events_dropped += 1
            return
        self._ev_t[i] = t_s
        self._ev_type[i] = kind
        self._ev_reason[i] = reason
        self._ev_value[i] = value
        self._ev_count = i + 1

    # -- between ticks ----------------------------------------------------------------------

    def drain_events(self) -> list[dict]:
        """Return and clear the queued events (call between ticks or at trial end).

        Returns
        -------
        list of dict
            One dict per event, oldest first, with keys ``t_s`` (tick time, s), ``type``
            (``"safety"``, ``"abort"``, ``"watchdog"``, ``"saturation"``, ``"slew"`` or
            ``"step"``), ``reason`` (text) and ``value`` (the offending value: position m,
            velocity m/s, requested force magnitude N, tick period s, requested step N; NaN
            for an abort).
        """
        out = [
            {
                "t_s": self._ev_t[i],
                "type": self._ev_type[i],
                "reason": self._ev_reason[i],
                "value": self._ev_value[i],
            }
            for i in range(self._ev_count)
        ]
        self._ev_count = 0
        return out
