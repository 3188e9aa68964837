"""The safety guard over a whole open-loop trial at once: :class:`WholeTrialGuard`.

A simulated hand that does not react to the force gives every input of a trial before its
first tick.  :meth:`WholeTrialGuard.apply_arrays` then computes the ticks where nothing engages
over the arrays and hands every other tick to the guard's own per-tick
:meth:`~motorlab.session.safety.SafetyGuard.apply`, bit for bit what the per-tick guard gives
(:meth:`WholeTrialGuard.apply_each`, its reference).  It is a base of
:class:`~motorlab.session.safety.SafetyGuard` and uses that class's state; live sessions never
call it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["GuardArrays", "WholeTrialGuard"]

# apply_arrays decides with numpy's hypot which ticks need no limit; apply uses math.hypot, which
# may round differently in the last bit.  A tick within this share of the force limit or of the
# step bound goes to apply, so the two can never decide differently (both are within an ulp or
# two of the exact norm: 1e-9 is millions of ulps).
_DECIDE_MARGIN = 1e-9

#: What the guard gives for a whole trial: the commanded fx and fy (N), the envelope and the
#: phase code of every tick.
GuardArrays = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class WholeTrialGuard:
    """The whole-trial methods of :class:`~motorlab.session.safety.SafetyGuard`."""

    def apply_each(self, *trial: np.ndarray) -> GuardArrays:
        """:meth:`apply` on every tick of a trial in turn (the reference of :meth:`apply_arrays`).

        ``trial`` is (t_s, x_m, v_m_s, fx_n, fy_n, y_m, vy_m_s), the arrays of
        :meth:`apply_arrays`, and the result is the same four arrays.
        """
        n = len(trial[0])
        fx_cmd = np.empty(n)
        fy_cmd = np.empty(n)
        envelope = np.empty(n)
        phase = np.zeros(n, dtype=np.uint8)
        rows = zip(*(np.asarray(a, float).tolist() for a in trial), strict=True)
        apply = self.apply
        for i, (ti, xi, vi, fi, fyi, yi, vyi) in enumerate(rows):
            fx_cmd[i], fy_cmd[i] = apply(ti, xi, vi, fi, fyi, y_m=yi, vy_m_s=vyi)
            envelope[i] = self.envelope
            phase[i] = self.phase_code
        return fx_cmd, fy_cmd, envelope, phase

    def apply_arrays(
        self,
        t_s: np.ndarray,
        x_m: np.ndarray,
        v_m_s: np.ndarray,
        fx_n: np.ndarray,
        fy_n: np.ndarray,
        y_m: np.ndarray,
        vy_m_s: np.ndarray,
    ) -> GuardArrays:
        """The whole trial at once: bit for bit what :meth:`apply` gives tick by tick.

        For a simulated hand that does not react to the force (every input known before the
        first tick).  Ticks where nothing engages (hand inside the limits, finite force within
        the force limit, step within the bound) are computed over the arrays; from the first
        tick where anything would engage, :meth:`apply` runs that tick itself, and the arrays
        resume at the next tick whose input state is again the one they assume (never after a
        trip: the ramp and the zero hold are :meth:`apply`'s).  The events, counters and final
        state are those of :meth:`apply_each`.  The envelope must be declared before the call
        (:meth:`schedule`, :meth:`allow_step`) and not change during the trial.

        Parameters
        ----------
        t_s : numpy.ndarray
            Time of every tick, s (consecutive ticks of one trial).
        x_m, v_m_s, y_m, vy_m_s : numpy.ndarray
            Hand position (m) and velocity (m/s) along and across the task axis, per tick.
        fx_n, fy_n : numpy.ndarray
            Requested force per tick, N.

        Returns
        -------
        fx_cmd, fy_cmd : numpy.ndarray
            The commanded force per tick, N.
        envelope : numpy.ndarray
            :attr:`envelope` after each tick.
        phase : numpy.ndarray of uint8
            :attr:`phase_code` after each tick.
        """
        t = np.asarray(t_s, float)
        x, v, fx, fy, y, vy = (np.asarray(a, float) for a in (x_m, v_m_s, fx_n, fy_n, y_m, vy_m_s))
        n = t.shape[0]
        rate = self.rate_hz
        if n == 0 or not np.all(np.abs(t) * rate < 2.0**52):  # also False for a non-finite time
            return self.apply_each(t, x, v, fx, fy, y, vy)
        ticks = np.rint(t * rate).astype(np.int64)  # round(t_s * rate_hz) of apply
        env = self._envelope_of(ticks)
        ws = self.workspace_limit_m
        vl = self.velocity_limit_m_s
        lim = self.force_limit_n
        with np.errstate(invalid="ignore", over="ignore"):
            prev_sx = np.empty(n)
            prev_sy = np.empty(n)
            prev_env = np.empty(n)
            prev_sx[0], prev_sy[0], prev_env[0] = self._slew_fx, self._slew_fy, self.envelope
            prev_sx[1:], prev_sy[1:], prev_env[1:] = fx[:-1], fy[:-1], env[:-1]
            # Written so that a NaN anywhere fails the test, as in apply.
            clear = (
                (np.abs(x) <= ws)
                & (np.abs(y) <= ws)
                & (np.abs(v) <= vl)
                & (np.abs(vy) <= vl)
                & (np.maximum(np.abs(fx), np.abs(fy)) <= lim)
                & (np.hypot(fx, fy) <= lim * (1.0 - _DECIDE_MARGIN))
            )
            allowed = self.max_step_n - np.abs(env - prev_env) * np.hypot(prev_sx, prev_sy)
            margin = _DECIDE_MARGIN * (self.max_step_n + lim)
            clear &= np.hypot(fx - prev_sx, fy - prev_sy) <= allowed - margin
        engaged = np.flatnonzero(~clear).tolist()
        engaged.append(n)
        fx_cmd = np.empty(n)
        fy_cmd = np.empty(n)
        envelope = np.empty(n)
        phase = np.zeros(n, dtype=np.uint8)
        apply = self.apply
        # The inputs of apply as Python floats: all at once when many ticks need them.
        rows = (t, x, v, fx, fy, y, vy)
        if len(engaged) > 64:
            rows = tuple(a.tolist() for a in rows)
        rt, rx, rv, rfx, rfy, ry, rvy = rows
        k = 0  # engaged[k] is the first engaged tick not yet passed
        i = 0
        # clear[i] assumed the state left by tick i - 1 (the guard's own at i = 0).
        assumed = not self.tripped
        while i < n:
            if assumed:
                while engaged[k] < i:
                    k += 1
                j = engaged[k]
                if j > i:
                    np.multiply(fx[i:j], env[i:j], out=fx_cmd[i:j])
                    np.multiply(fy[i:j], env[i:j], out=fy_cmd[i:j])
                    envelope[i:j] = env[i:j]
                    last = j - 1
                    self._slew_fx = float(fx[last])
                    self._slew_fy = float(fy[last])
                    self.envelope = float(env[last])
                    self._last_fx = float(fx_cmd[last])
                    self._last_fy = float(fy_cmd[last])
                    self._last_t_s = float(t[last])
                    i = j
                    if i == n:
                        break
            fxi = float(rfx[i])
            fyi = float(rfy[i])
            fx_cmd[i], fy_cmd[i] = apply(float(rt[i]), float(rx[i]), float(rv[i]), fxi, fyi,
                                         y_m=float(ry[i]), vy_m_s=float(rvy[i]))  # fmt: skip
            envelope[i] = self.envelope
            phase[i] = self.phase_code
            # The arrays' view of tick i + 1 holds if this tick left the state a clear tick
            # leaves: not tripped, the request passed on unchanged, the declared envelope.
            assumed = (
                not self.tripped
                and self._slew_fx == fxi
                and self._slew_fy == fyi
                and self.envelope == env[i]
            )
            i += 1
        return fx_cmd, fy_cmd, envelope, phase

    def _envelope_of(self, ticks: np.ndarray) -> np.ndarray:
        # 1 wherever envelope_at gives exactly 1 (past the rise, before the fall); envelope_at
        # itself on the ticks of the fades, so every value is its own.
        edge = ticks - self._onset < self.ramp_up_ticks
        if self._end >= 0:
            edge |= self._end - ticks < self.ramp_ticks
        env = np.ones(ticks.shape[0])
        at = self.envelope_at
        for i in np.flatnonzero(edge).tolist():
            env[i] = at(int(ticks[i]))
        return env
