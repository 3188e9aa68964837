"""A simulated participant for planar reaching: a two-state learner moving a damped limb.

Pure and seeded: no device I/O, no files.  One :class:`ReachingLearner` is one participant;
:meth:`ReachingLearner.reach` makes one trial of a compiled reaching schedule
(:class:`motorlab.tasks.reaching.schedule.ReachTrial`) at the haptic rate and then learns
from it.

What the learner carries between trials is the two-state model of Smith, Ghazizadeh &
Shadmehr (2006, PLoS Biology 4: e179), with the same update, in the same operation order, as
:func:`motorlab.analysis.statespace.simulate_state_space` (so the two agree exactly)::

    x(n) = x_f(n) + x_s(n)
    e(n) = f(n) - x(n)        (0 on channel and visual-clamp trials: the error is clamped)
    x_f(n+1) = A_f x_f(n) + B_f e(n),   x_s(n+1) = A_s x_s(n) + B_s e(n)

``x`` and ``f`` are in units of the *exposure* perturbation (the first curl field or
rotation the learner meets, or the one it is given): ``f`` is +1 in that field, -1 in the
opposite one (the counter-exposure), 0 without a field (baseline, washout, null catch trials).
Motor noise changes the movement, not the error the learner learns from, so the truth ``x`` of
a noisy learner is still exactly the model's.

How ``x`` shows in a movement (frame and signs as in :mod:`motorlab.tasks.reaching.engine`: x right,
y forward, ``u`` the unit direction start -> target, ``n`` its left normal):

- planned path: a straight minimum-jerk reach (Flash & Hogan 1985, J Neurosci 5: 1688) from
  the start over ``reach_duration_s``, then a hold of ``end_hold_s``; it ends on the target,
  turned by the aim (below);
- curl-field learner: a feedforward lateral force ``-x B_exp v_planned`` (projected on ``n``),
  the force that would cancel ``x`` times the exposure field on the planned movement, plus a
  per-trial motor-noise force with the shape of the planned speed profile;
- rotation learner: the planned path aims ``-x angle_exp`` away from the target, so a full
  adaptation cancels the cursor's rotation;
- every learner: per-trial aim noise on every trial but channel trials (whose wall holds the
  hand on the line, and whose force should show the feedforward push only).

Along the target line the hand follows its plan exactly (the along-line part of a field's
force is taken up by the hand's own control: a simplification; the lateral error is what
reaching studies measure).  Across the line the hand is a mass-spring-damper about its planned
path (``limb_mass_kg``, ``limb_stiffness_n_per_m``, ``limb_damping_n_s_per_m``) driven by the
hand's push and the outside force: on curl trials the field on the actual velocity (the
lateral part of ``B v``; for a curl ``n . B n = 0``, for a general matrix that term acts as
extra damping); on null / no-field trials nothing, so the push shows as an after-effect
opposite to the field; on channel trials the channel's wall, modelled as the stiff spring and
damper the engine renders (``F = -(k d + b d_dot) n``): the hand keeps the small lateral
motion the wall allows (about a millimetre), and the recorded force is
:func:`motorlab.tasks.reaching.engine.channel_force` on the recorded motion.  The linear lateral
system is discretised exactly (zero-order hold on the force at ``rate_hz``, as a device
holds a command over one period) and run by ``scipy.signal.lfilter``: one trial is a few
array operations, not a Python loop over samples.

Because the limb's own impedance takes part of the push, a channel reads a little less than
the push: ``(k_w + b_w s) / (m s^2 + (b + b_w) s + k + k_w)`` of it, 0.91 at rest; the
regression of the recorded force on the ideal one gives 0.92 over a 0.45 s reach for a
3000 N/m, 50 N s/m wall and the default limb (as with a real channel).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorlab.devices.simbase import ModelParameterError, check_positive, stream_rng
from motorlab.errors import DeviceError
from motorlab.tasks.reaching.engine import (
    channel_force,
    clamp_cursor,
    field_force,
    rotate_cursor,
)
from motorlab.tasks.reaching.schedule import PlannedPerturbation, ReachTrial

__all__ = [
    "TRUTH_COLUMNS",
    "ReachResult",
    "ReachingLearner",
    "ReachingLearnerParams",
    "error_clamped",
    "exposure_perturbation",
    "minimum_jerk",
    "perturbation_size",
    "scripted_outcome",
    "target_position_m",
]

#: Columns of :meth:`ReachResult.truth_row`, in order (one row per trial of a truth.csv).
TRUTH_COLUMNS = ("participant", "trial", "phase", "x_fast", "x_slow", "x")


@dataclass(frozen=True)
class ReachingLearnerParams:
    """Parameters of the simulated reaching participant.

    Attributes
    ----------
    a_fast, b_fast, a_slow, b_slow : float
        Retention and learning rate per trial of the fast and slow processes: 0.92, 0.03,
        0.996, 0.004, the values Smith, Ghazizadeh & Shadmehr (2006, PLoS Biol 4: e179) use
        to simulate their model (the set ``tests/reaching/test_statespace.py`` quotes as
        ``SMITH``; quoted from memory, not re-read).  With them the shipped
        spontaneous-recovery protocol shows the paradigm's rebound.  Constraints as in
        :mod:`motorlab.analysis.statespace`: ``0 < a_fast < a_slow < 1``,
        ``0 < b_slow < b_fast < 1``.
    force_noise_n : float
        Sd of the per-trial lateral motor-noise force, N (0.5): its amplitude is drawn once
        per trial and it follows the desired speed profile (peak at mid-reach), so a trial's
        path bends one way or the other.  A round value, about 8 % of the 15 N s/m curl at
        the default reach's 0.42 m/s peak speed; not fitted to data.
    aim_noise_deg : float
        Sd of the per-trial aim direction noise, deg, on every trial but channel trials (2.0;
        a round value: directional errors of unperturbed centre-out reaches are a few
        degrees).
    channel_noise_n : float
        Sd of the white force noise the hand adds, per sample, to its push on channel
        trials, N (0.3): the measurement noise of the channel force.  It acts on the hand
        (the wall's spring and the limb low-pass it), so the recorded force stays the
        engine's channel formula on the recorded motion.
    reach_duration_s : float
        Duration of the minimum-jerk reach, s (0.45: inside the 0.35-0.6 s window the
        shipped curl protocols reward).
    end_hold_s : float
        Hold at the target after the reach, s (0.15).
    limb_mass_kg : float
        Lateral endpoint mass of arm and handle, kg (1.0: the order of the hand's
        endpoint inertia in the horizontal plane; a round value).
    limb_stiffness_n_per_m : float
        Lateral stiffness of the hand about its desired path, N/m (300: the order of the
        static hand stiffness Mussa-Ivaldi, Hogan & Bizzi 1985, J Neurosci 5: 2732 report,
        a few hundred N/m; a round value).  It turns an uncompensated lateral force into a
        lateral deviation: the default 15 N s/m curl gives a first-trial error of about 2 cm.
    limb_damping_n_s_per_m : float
        Lateral damping of the hand, N s/m (10: the order of hand viscosities reported for
        posture and slow movement, about 5-20 N s/m; a round value).
    no_start_fraction, timeout_fraction : float
        Shares of the runs scripted as a no-start (the hand never holds still in the start:
        the session drops the attempt with reason ``no_start`` and runs the trial again) and
        as a timeout (the reach is so slow that it does not arrive within the protocol's
        ``max_movement_s``), drawn per run from the seed (:func:`scripted_outcome`); 0 by
        default, at most 1 together.  For testing the trial-validity rules.
    """

    a_fast: float = 0.92
    b_fast: float = 0.03
    a_slow: float = 0.996
    b_slow: float = 0.004
    force_noise_n: float = 0.5
    aim_noise_deg: float = 2.0
    channel_noise_n: float = 0.3
    reach_duration_s: float = 0.45
    end_hold_s: float = 0.15
    limb_mass_kg: float = 1.0
    limb_stiffness_n_per_m: float = 300.0
    limb_damping_n_s_per_m: float = 10.0
    no_start_fraction: float = 0.0
    timeout_fraction: float = 0.0

    def __post_init__(self) -> None:
        for name in ("reach_duration_s", "limb_mass_kg"):
            check_positive(name, getattr(self, name))
        for name in (
            "force_noise_n",
            "aim_noise_deg",
            "channel_noise_n",
            "end_hold_s",
            "limb_stiffness_n_per_m",
            "limb_damping_n_s_per_m",
        ):
            check_positive(name, getattr(self, name), allow_zero=True)
        for name in ("no_start_fraction", "timeout_fraction"):
            check_positive(name, getattr(self, name), allow_zero=True)
            if not getattr(self, name) <= 1.0:
                raise ModelParameterError(
                    f"{name}: expected a share in [0, 1], found {getattr(self, name)!r}"
                )
        if not self.no_start_fraction + self.timeout_fraction <= 1.0:
            raise ModelParameterError(
                "no_start_fraction, timeout_fraction: expected shares adding up to at most 1, "
                f"found {self.no_start_fraction!r} + {self.timeout_fraction!r}"
            )
        for name in ("a_fast", "b_fast", "a_slow", "b_slow"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and 0.0 < v < 1.0):
                raise ModelParameterError(f"{name}: expected a number in (0, 1), found {v!r}")
        if not self.a_fast < self.a_slow:
            raise ModelParameterError(
                f"a_fast, a_slow: expected a_fast < a_slow (the fast process forgets faster),"
                f" found {self.a_fast!r} >= {self.a_slow!r}"
            )
        if not self.b_slow < self.b_fast:
            raise ModelParameterError(
                f"b_fast, b_slow: expected b_slow < b_fast (the fast process learns faster),"
                f" found {self.b_slow!r} >= {self.b_fast!r}"
            )

    @property
    def state_space(self) -> dict[str, float]:
        """The learning parameters as :func:`~motorlab.analysis.statespace.simulate_state_space`
        takes them (``a_fast, b_fast, a_slow, b_slow``)."""
        return {
            "a_fast": self.a_fast,
            "b_fast": self.b_fast,
            "a_slow": self.a_slow,
            "b_slow": self.b_slow,
        }


@dataclass(frozen=True, eq=False)
class ReachResult:
    """One simulated reach: the samples at the haptic rate and the learner's truth.

    Attributes
    ----------
    participant : str
    trial : int
        1-based number of the trial in this learner's life (the order of :meth:`reach` calls).
    phase : str
        The trial's phase name.
    rendered : str
        What the trial applied (:attr:`ReachTrial.rendered`): curl, rotation, none, channel,
        clamp.
    start_m, target_m : ndarray, shape (2,)
        Ends of the reach, m.
    t_s : ndarray, shape (N,)
        Sample times from movement onset, s (``k / rate_hz``).
    hand_m, velocity_m_s : ndarray, shape (N, 2)
        Hand position (m) and velocity (m/s).
    cursor_m : ndarray, shape (N, 2)
        What the display shows: the hand, the hand rotated about the start (rotation trials),
        or the hand's distance along the target line (clamp trials).
    force_n : ndarray, shape (N, 2)
        The force the device commands: ``field_force(B, velocity_m_s)`` on curl trials,
        ``channel_force(hand_m, velocity_m_s, start, target, k, b)`` on channel trials, zero
        otherwise.
    push_n : ndarray, shape (N, 2)
        The hand's own lateral push (feedforward compensation plus motor and, on channel
        trials, measurement noise), N, along the line's normal.
    aim_offset_deg : float
        Direction of the hand's planned path relative to the target, deg, counter-clockwise
        positive: ``-x angle_exp`` for a rotation learner, plus aim noise (0 on channel
        trials).
    x_fast, x_slow, x : float
        The learner's states and adaptation before the trial (units of the exposure).
    perturbation : float
        ``f``, the trial's perturbation in units of the exposure (+1, 0, -1; 0 when clamped).
    clamped : bool
        True on channel and visual-clamp trials (no error to learn from).
    error : float
        ``e``, the error the learner learnt from on this trial (0 when clamped).
    """

    participant: str
    trial: int
    phase: str
    rendered: str
    start_m: NDArray[np.float64] = field(repr=False)
    target_m: NDArray[np.float64] = field(repr=False)
    t_s: NDArray[np.float64] = field(repr=False)
    hand_m: NDArray[np.float64] = field(repr=False)
    velocity_m_s: NDArray[np.float64] = field(repr=False)
    cursor_m: NDArray[np.float64] = field(repr=False)
    force_n: NDArray[np.float64] = field(repr=False)
    push_n: NDArray[np.float64] = field(repr=False)
    aim_offset_deg: float
    x_fast: float
    x_slow: float
    x: float
    perturbation: float
    clamped: bool
    error: float

    @property
    def lateral_error_m(self) -> NDArray[np.float64]:
        """Signed perpendicular distance of the hand from the line start -> target, m (N,).

        Positive to the left seen from the start (``motorlab.tasks.reaching.engine`` convention).
        """
        d = self.target_m - self.start_m
        n = np.array([-d[1], d[0]]) / math.hypot(d[0], d[1])
        return (self.hand_m - self.start_m) @ n

    @property
    def peak_lateral_error_m(self) -> float:
        """The lateral error of largest magnitude over the trial, with its sign, m."""
        e = self.lateral_error_m
        return float(e[int(np.argmax(np.abs(e)))])

    def truth_row(self) -> dict[str, object]:
        """One row of a truth.csv: the columns :data:`TRUTH_COLUMNS`, in order."""
        return {
            "participant": self.participant,
            "trial": self.trial,
            "phase": self.phase,
            "x_fast": self.x_fast,
            "x_slow": self.x_slow,
            "x": self.x,
        }


def minimum_jerk(
    t_s: ArrayLike, duration_s: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Minimum-jerk progress from 0 to 1 over ``duration_s`` and its rate (1/s).

    ``s = 10 tau^3 - 15 tau^4 + 6 tau^5`` with ``tau = t / duration`` clipped to [0, 1]
    (Flash & Hogan 1985): zero velocity and acceleration at both ends, peak rate
    ``1.875 / duration`` at mid-movement.
    """
    tau = np.clip(np.asarray(t_s, dtype=float) / duration_s, 0.0, 1.0)
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    ds = 30.0 * tau**2 * (1.0 - tau) ** 2 / duration_s
    return s, ds


def target_position_m(
    direction_deg: float, distance_m: float, start_m: ArrayLike = (0.0, 0.0)
) -> NDArray[np.float64]:
    """The target of a centre-out reach: ``distance_m`` from the start at ``direction_deg``.

    0 deg is +x (right), counter-clockwise positive (90 deg forward), as in the protocol.
    """
    a = math.radians(float(direction_deg))
    return np.asarray(start_m, dtype=float) + float(distance_m) * np.array(
        [math.cos(a), math.sin(a)]
    )


def exposure_perturbation(trials) -> PlannedPerturbation | None:
    """The perturbation the adaptation is measured in: the first curl or rotation of ``trials``.

    Parameters
    ----------
    trials : iterable of ReachTrial
        A compiled schedule's trials (``plan.trials``), in order.

    Returns
    -------
    PlannedPerturbation or None
        None when no trial has a perturbation (a baseline-only protocol: nothing to learn).
    """
    for t in trials:
        if t.perturbation.kind != "none":
            return t.perturbation
    return None


def error_clamped(trial: ReachTrial) -> bool:
    """True on trials without a movement error to learn from: force channels, visual clamps."""
    return trial.rendered in ("channel", "clamp")


def perturbation_size(trial: ReachTrial, exposure: PlannedPerturbation | None) -> float:
    """``f``: the trial's perturbation in units of ``exposure`` (+1 it, -1 its opposite, 0 none).

    For a curl, the projection of the trial's B on the exposure's (Frobenius inner product
    over the exposure's squared norm); for a rotation, the ratio of the angles.  0 on trials
    that render no perturbation (including null catch trials) and on clamped trials (the model
    ignores ``f`` there).

    Raises
    ------
    DeviceError
        The trial's perturbation is of another kind than the exposure (a curl trial for a
        rotation learner), or there is no exposure for a perturbed trial.
    """
    rendered = trial.rendered
    if rendered in ("none", "channel", "clamp"):
        return 0.0
    p = trial.perturbation
    if exposure is None or exposure.kind != p.kind:
        found = "no exposure" if exposure is None else f"a {exposure.kind} exposure"
        raise DeviceError(
            f"trial {trial.phase}[{trial.index_in_phase}]: a {p.kind} trial for a learner"
            f" with {found}; expected a {p.kind} exposure to measure it against"
        )
    if p.kind == "curl":
        b = np.asarray(p.B_n_s_per_m, dtype=float)
        b_exp = np.asarray(exposure.B_n_s_per_m, dtype=float)
        return float(np.sum(b * b_exp) / np.sum(b_exp * b_exp))
    return float(p.angle_deg) / float(exposure.angle_deg)  # type: ignore[arg-type]


def _lateral_filters(mass: float, damping: float, stiffness: float, dt: float):
    """lfilter coefficients from a lateral force to (position, velocity) of the limb.

    ``m y'' + b y' + k y = F`` discretised exactly with a zero-order hold on ``F``; the
    filter's output at sample j is the state at sample j from the forces of samples < j
    (one-sample delay: the force of a sample acts over the following interval).
    """
    from scipy.linalg import expm
    from scipy.signal import ss2tf

    a = np.array([[0.0, 1.0], [-stiffness / mass, -damping / mass]])
    # Augmented exponential gives the ZOH input matrix without inverting a (k may be 0).
    aug = np.zeros((3, 3))
    aug[:2, :2] = a * dt
    aug[1, 2] = dt / mass
    e = expm(aug)
    ad, bd = e[:2, :2], e[:2, 2:3]
    num, den = ss2tf(ad, bd, np.eye(2), np.zeros((2, 1)))
    return num, den


class ReachingLearner:
    """One simulated reaching participant: a two-state learner with a damped lateral limb.

    Parameters
    ----------
    params : ReachingLearnerParams
    participant : str
        Pseudonymous participant id; with ``seed`` it keys every random draw.
    seed : int
        The user's seed (non-negative).
    exposure : PlannedPerturbation, optional
        The perturbation ``x`` is measured in (:func:`exposure_perturbation` of the plan).
        When not given, the learner takes the first curl or rotation it meets; before that its
        adaptation is zero, so nothing depends on the choice.

    Notes
    -----
    Trial k's noise comes from its own stream (``stream_rng(seed, participant, "reach", k)``),
    so a trial's draws do not depend on how many draws earlier trials took.
    """

    def __init__(
        self,
        params: ReachingLearnerParams | None = None,
        *,
        participant: str,
        seed: int,
        exposure: PlannedPerturbation | None = None,
    ) -> None:
        self.params = params if params is not None else ReachingLearnerParams()
        self.participant = str(participant)
        self.seed = seed
        stream_rng(seed, self.participant)  # validates the seed now, not on the first reach
        self.exposure = exposure
        self.x_fast = 0.0
        self.x_slow = 0.0
        self.trials_done = 0
        self._filters: dict[tuple[float, float, float], tuple] = {}

    @property
    def x(self) -> float:
        """The adaptation the learner brings to its next trial, ``x_fast + x_slow``."""
        return self.x_fast + self.x_slow

    def _filter(self, damping: float, stiffness: float, rate_hz: float):
        key = (damping, stiffness, rate_hz)
        if key not in self._filters:
            self._filters[key] = _lateral_filters(
                self.params.limb_mass_kg, damping, stiffness, 1.0 / rate_hz
            )
        return self._filters[key]

    def reach(
        self,
        trial: ReachTrial,
        *,
        start_m: ArrayLike,
        target_m: ArrayLike,
        rate_hz: float,
        duration_s: float | None = None,
    ) -> ReachResult:
        """Make one reach of ``trial`` at ``rate_hz``, then learn from it.

        Parameters
        ----------
        trial : ReachTrial
            One trial of a compiled schedule.
        start_m, target_m : array_like, shape (2,)
            Start and target positions, m (:func:`target_position_m`).
        rate_hz : float
            Sampling rate of the trial (the protocol's haptic rate), Hz.
        duration_s : float, optional
            This reach's duration instead of ``reach_duration_s`` (a scripted slow reach).

        Returns
        -------
        ReachResult
            The samples and the learner's state before the trial; the learner's state
            afterwards is the two-state update by the trial's error.
        """
        p = self.params
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise DeviceError(f"rate_hz: expected a finite rate > 0 Hz, found {rate_hz!r}")
        start = np.asarray(start_m, dtype=float).reshape(2)
        target = np.asarray(target_m, dtype=float).reshape(2)
        span = target - start
        distance = math.hypot(span[0], span[1])
        if not (math.isfinite(distance) and distance > 0):
            raise DeviceError("target_m: expected a finite point other than start_m")
        if self.exposure is None and trial.perturbation.kind != "none":
            self.exposure = trial.perturbation
        exposure = self.exposure
        f = perturbation_size(trial, exposure)
        clamped = error_clamped(trial)
        xf, xs = self.x_fast, self.x_slow
        x = xf + xs
        self.trials_done += 1
        rng = stream_rng(self.seed, self.participant, "reach", self.trials_done)
        z_force, z_aim = rng.standard_normal(2)

        duration = p.reach_duration_s if duration_s is None else float(duration_s)
        n_samples = round((duration + p.end_hold_s) * rate_hz) + 1
        t = np.arange(n_samples) / rate_hz
        s, ds = minimum_jerk(t, duration)
        rendered = trial.rendered

        # Aim: a rotation learner turns its planned path by -x times the exposure's angle;
        # every trial but a channel (whose wall holds the hand on the line) has aim noise.
        aim_deg = 0.0
        if exposure is not None and exposure.kind == "rotation":
            aim_deg = -x * float(exposure.angle_deg)  # type: ignore[arg-type]
        if rendered != "channel":
            aim_deg += p.aim_noise_deg * z_aim
        a = math.radians(aim_deg)
        # Everything in the target line's frame: u along it, n its left normal.
        u = span / distance
        n = np.array([-u[1], u[0]])
        progress = distance * s
        rate = distance * ds  # m/s along the planned path
        along, along_v = progress * math.cos(a), rate * math.cos(a)
        lat_p, lat_p_v = progress * math.sin(a), rate * math.sin(a)
        planned_v = along_v[:, None] * u + lat_p_v[:, None] * n

        # The hand's push across the line: x times the force that cancels the exposure field
        # on the planned movement, plus motor noise shaped like the speed profile.
        push_lat = p.force_noise_n * z_force * ds / ds.max()
        if exposure is not None and exposure.kind == "curl" and x != 0.0:
            push_lat = push_lat - x * (field_force(exposure.B_n_s_per_m, planned_v) @ n)
        if rendered == "channel":
            push_lat = push_lat + p.channel_noise_n * rng.standard_normal(n_samples)

        # The limb about its planned path: m d'' + b d' + k d = push + outside force, d the
        # lateral deviation from the plan; the outside force's terms in d' and d move to the
        # left-hand side (extra damping and stiffness), its other terms drive.
        damping, stiffness = p.limb_damping_n_s_per_m, p.limb_stiffness_n_per_m
        drive = push_lat
        if rendered == "curl":
            b = np.asarray(trial.perturbation.B_n_s_per_m, dtype=float)
            # Lateral part of B v on v = v_along u + (lat_p' + d') n.
            nbu, nbn = float(n @ b @ u), float(n @ b @ n)
            drive = drive + nbu * along_v + nbn * lat_p_v
            damping -= nbn
        elif rendered == "channel":
            ch = trial.channel
            k_w, b_w = ch.stiffness_n_per_m, ch.damping_n_s_per_m  # type: ignore[union-attr]
            # -(k_w y + b_w y') with y = lat_p + d.
            drive = drive - k_w * lat_p - b_w * lat_p_v
            stiffness += k_w
            damping += b_w
        num, den = self._filter(damping, stiffness, float(rate_hz))
        from scipy.signal import lfilter

        lat = lat_p + lfilter(num[0], den, drive)
        lat_v = lat_p_v + lfilter(num[1], den, drive)
        hand = start + along[:, None] * u + lat[:, None] * n
        vel = along_v[:, None] * u + lat_v[:, None] * n
        push = push_lat[:, None] * n
        if rendered == "curl":
            force = field_force(trial.perturbation.B_n_s_per_m, vel)
        elif rendered == "channel":
            force = channel_force(hand, vel, start, target, k_w, b_w)
        else:
            force = np.zeros((n_samples, 2))

        if rendered == "rotation":
            cursor = rotate_cursor(hand, start, math.radians(float(trial.perturbation.angle_deg)))
        elif rendered == "clamp":
            cursor = clamp_cursor(hand, start, target)
        else:
            cursor = hand.copy()

        # The learning update: the same operations, in the same order, as
        # motorlab.analysis.statespace_model.run_states, so x agrees with simulate_state_space
        # exactly.
        e = 0.0 if clamped else f - x
        self.x_fast = p.a_fast * xf + p.b_fast * e
        self.x_slow = p.a_slow * xs + p.b_slow * e
        return ReachResult(
            participant=self.participant,
            trial=self.trials_done,
            phase=trial.phase,
            rendered=rendered,
            start_m=start,
            target_m=target,
            t_s=t,
            hand_m=hand,
            velocity_m_s=vel,
            cursor_m=cursor,
            force_n=force,
            push_n=push,
            aim_offset_deg=float(aim_deg),
            x_fast=xf,
            x_slow=xs,
            x=x,
            perturbation=f,
            clamped=clamped,
            error=e,
        )


def scripted_outcome(
    params: ReachingLearnerParams, seed: int, participant: str, run: int
) -> str | None:
    """``no_start``, ``timeout`` or None: what run ``run`` is scripted to be.

    One uniform draw per (seed, participant, run), on a stream of its own (the reaches' noise
    is unchanged): below ``no_start_fraction`` a no-start, below the two shares together a
    timeout.  None whenever both shares are 0 (the default).
    """
    if not (params.no_start_fraction or params.timeout_fraction):
        return None
    u = float(stream_rng(seed, participant, "scripted-validity", run).random())
    if u < params.no_start_fraction:
        return "no_start"
    if u < params.no_start_fraction + params.timeout_fraction:
        return "timeout"
    return None


def load_learner_params(path) -> ReachingLearnerParams:
    """The reaching learner's parameters with a YAML file's values applied (``--params``)."""
    from motorlab.devices.params import load_model_params

    return load_model_params(path, "reaching", cls=ReachingLearnerParams)
