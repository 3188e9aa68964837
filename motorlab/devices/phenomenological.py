"""``sim:phenomenological``: a participant whose excitation frequency follows a known path.

Before the catch the hand oscillates at L0; from the switch time t_c on the frequency approaches
Linf exponentially at the rate tau,

    f(t) = Linf - (Linf - L0) exp(-tau (t - t_c)),        t >= t_c

(docs/task.md §5, with the source's swapped L0 / Linf put right).  The hand position is
x1(t) = A(t) sin(2 pi integral f), with Ornstein-Uhlenbeck frequency jitter and slow amplitude
variation on top and a smooth ramp-in from rest.  Because the path is known, analysis accuracy
can be measured against it: every trial exposes its truth (l0_hz, linf_hz, tau_per_s).

One implementation, two faces:

- the vectorised generator (``draw_participant_effects``, ``draw_system_effects``,
  ``draw_catch_trials``, ``draw_learning_trials``, ``draw_noise``, ``synthesise``, ``generate``)
  builds whole batches of trials as 2-D arrays (n_trials x n_samples) with no per-trial Python
  loop, for the power analysis;
- the Device face, :class:`PhenomenologicalParticipant`, draws one trial through those same
  functions at ``start_trial`` (open loop: the force it is sent does not change its motion) and
  plays it back tick by tick.

The noise processes live on a fixed grid of knots (``noise_knot_s``) and are interpolated in
closed form (frequency linearly, so the phase integral is exact; amplitude with a C1 smoothstep),
so a trial is one continuous signal: sampled at 50 Hz it equals the 500 Hz signal taken every
tenth sample, and v1 is the exact time derivative of x1.

The parameters are in :mod:`.phenomenological_params`, the vectorised generator in
:mod:`.phenomenological_batch` (with its memory budget); this module is the Device face, and
gathers the public names of the three.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from motorlab.devices.base import Capabilities, HandState, TrialInfo
from motorlab.devices.phenomenological_batch import (
    ParticipantEffects,
    SystemEffects,
    TrialBatch,
    TrialNoise,
    draw_catch_trials,
    draw_learning_trials,
    draw_noise,
    draw_participant_effects,
    draw_system_effects,
    frequency_path_hz,
    generate,
    learning_error_sd,
    n_knots_for,
    synthesise,
    trials_per_chunk,
)
from motorlab.devices.phenomenological_params import (
    HIGH_NOMINAL_IMPEDANCE_GAIN_N_M,
    PhenomenologicalParams,
)
from motorlab.devices.simbase import ModelParameterError, stream_rng, system_label
from motorlab.errors import DeviceError

__all__ = [
    "HIGH_NOMINAL_IMPEDANCE_GAIN_N_M",
    "STILL_SCALE",
    "TRUTH_COLUMNS",
    "ParticipantEffects",
    "PhenomenologicalParams",
    "PhenomenologicalParticipant",
    "SystemEffects",
    "TrialBatch",
    "TrialNoise",
    "TrialTruth",
    "draw_catch_trials",
    "draw_learning_trials",
    "draw_noise",
    "draw_participant_effects",
    "draw_system_effects",
    "frequency_path_hz",
    "generate",
    "learning_error_sd",
    "n_knots_for",
    "synthesise",
    "trials_per_chunk",
]

#: How much of its usual path the hand moves in a scripted still catch trial
#: (``PhenomenologicalParams.still_catch_share``): 0.4 mm at the median 4 cm amplitude.
STILL_SCALE = 0.01

#: Columns of a study's truth.csv, in order (what ``TrialTruth.as_row`` returns).
TRUTH_COLUMNS = ("participant", "seating", "run", "system", "l0_hz", "linf_hz", "tau_per_s")


@dataclass(frozen=True)
class TrialTruth:
    """The true parameters of one simulated trial (a row of a study's truth.csv).

    For learning and wash-out trials ``l0_hz == linf_hz`` is the trial's frequency and
    ``tau_per_s`` is NaN; ``system`` is the catch system's label for catch trials.
    """

    participant: str
    seating: str
    run: int
    kind: str
    system: str
    l0_hz: float
    linf_hz: float
    tau_per_s: float

    def as_row(self) -> dict[str, Any]:
        """The truth.csv columns (``TRUTH_COLUMNS``) of this trial."""
        return {name: getattr(self, name) for name in TRUTH_COLUMNS}


class PhenomenologicalParticipant:
    """The phenomenological participant as a :class:`~motorlab.devices.base.Device` (open loop).

    Parameters
    ----------
    params : PhenomenologicalParams, optional
        Defaults to ``PhenomenologicalParams()``.
    participant : str
        The participant id; with ``seed`` it fixes the participant's random effects.
    seed : int
        The user's seed.

    Notes
    -----
    Random streams are keyed by (seed, participant, ...): the participant's effects by
    ("participant",), a participant x system effect by ("system", label), a trial by
    ("trial", seating, run, kind).  A trial is therefore the same whatever ran before it.  The
    learning curve counts the learning trials this object has started (over all seatings), so
    one object per participant carried across seatings models accumulating practice.
    """

    name = "sim:phenomenological"
    capabilities = Capabilities(
        realtime=False, simulated=True, has_truth=True, open_loop=True, has_practice=True
    )

    def __init__(
        self, params: PhenomenologicalParams | None = None, *, participant: str, seed: int = 0
    ) -> None:
        self.params = params if params is not None else PhenomenologicalParams()
        if not isinstance(self.params, PhenomenologicalParams):
            raise ModelParameterError(
                f"params: expected PhenomenologicalParams, found {type(self.params).__name__}"
            )
        self.participant = str(participant)
        self.seed = seed
        rng = stream_rng(seed, self.participant, "participant")
        self.effects = draw_participant_effects(self.params, rng, 1)
        self.learning_trials_done = 0
        self._system_effects: dict[str, SystemEffects] = {}
        self._info: TrialInfo | None = None
        self._truth: TrialTruth | None = None
        self._draws: tuple[TrialBatch, TrialNoise] | None = None
        self._x1: np.ndarray | None = None
        self._v1: np.ndarray | None = None
        self.last_force_n = (0.0, 0.0)
        self._closed = False

    # -- properties --------------------------------------------------------------------------

    @property
    def truth(self) -> TrialTruth | None:
        """Truth of the current (or last) trial; None before the first trial."""
        return self._truth

    @property
    def trial_draws(self) -> tuple[TrialBatch, TrialNoise] | None:
        """The current trial's draws (one-trial batch and its noise), for ``synthesise``."""
        return self._draws

    @property
    def trial_signal(self) -> tuple[np.ndarray, np.ndarray]:
        """The current trial's (x1_m, v1_m_s) arrays, one entry per tick."""
        if self._x1 is None:
            raise DeviceError("sim:phenomenological: no trial started; call start_trial first")
        return self._x1, self._v1

    def system_effects(self, system: Any) -> SystemEffects:
        """This participant's random effects on ``system`` (drawn once, keyed by its label)."""
        label = system_label(system)
        if label not in self._system_effects:
            rng = stream_rng(self.seed, self.participant, "system", label)
            self._system_effects[label] = draw_system_effects(self.params, rng, 1, 1)
        return self._system_effects[label]

    # -- Device ------------------------------------------------------------------------------

    def start_trial(self, info: TrialInfo) -> None:
        """Draw the trial and synthesise its whole hand trajectory at ``info.rate_hz``."""
        if self._closed:
            raise DeviceError("sim:phenomenological: start_trial after close")
        if str(info.participant) != self.participant:
            raise DeviceError(
                f"sim:phenomenological: built for participant {self.participant!r}, "
                f"asked to run {info.participant!r}"
            )
        if not info.systems:
            raise DeviceError(f"trial {info.run}: expected at least one system, found none")
        rng = stream_rng(self.seed, self.participant, "trial", info.seating, info.run, info.kind)
        catch = len(info.systems) >= 2 and info.switch_time_s is not None
        if catch:
            start, catch_system = info.systems[0], info.systems[1]
            batch = draw_catch_trials(
                self.params,
                self.effects,
                self.system_effects(catch_system),
                start,
                [catch_system],
                1,
                rng,
                switch_time_s=info.switch_time_s,
            )
            label = system_label(catch_system)
        else:
            system = info.systems[0]
            if info.kind == "learning":
                self.learning_trials_done += 1
                index = self.learning_trials_done
            else:
                index = np.inf  # wash-out: a practised trial
            batch = draw_learning_trials(self.params, self.effects, system, [index], rng)
            label = system_label(system)
        batch = batch.ravel()
        noise = draw_noise(self.params, rng, 1, info.duration_s)
        _, x1, v1 = synthesise(
            batch,
            noise,
            duration_s=info.duration_s,
            rate_hz=info.rate_hz,
            ramp_s=self.params.ramp_s,
        )
        self._info = info
        self._draws = (batch, noise)
        self._x1, self._v1 = x1[0], v1[0]
        if catch and self.params.still_catch_share > 0 and self._still(info):
            self._x1, self._v1 = self._x1 * STILL_SCALE, self._v1 * STILL_SCALE
        self._truth = TrialTruth(
            participant=self.participant,
            seating=str(info.seating),
            run=int(info.run),
            kind=str(info.kind),
            system=label,
            l0_hz=float(batch.l0_hz[0]),
            linf_hz=float(batch.linf_hz[0]),
            tau_per_s=float(batch.tau_per_s[0]),
        )

    def _still(self, info: TrialInfo) -> bool:
        """Whether this catch trial is a scripted still one (its own stream: the other
        trials' draws are those of a study without still trials)."""
        rng = stream_rng(self.seed, self.participant, "still", info.seating, info.run)
        return bool(rng.random() < self.params.still_catch_share)

    def read(self, t_s: float) -> HandState:
        """Hand state at the tick nearest ``t_s`` (the last tick past the trial's end)."""
        if self._x1 is None or self._info is None:
            raise DeviceError("sim:phenomenological: read before start_trial")
        n = min(max(round(float(t_s * self._info.rate_hz)), 0), self._x1.shape[0] - 1)
        return HandState(x_m=float(self._x1[n]), v_m_s=float(self._v1[n]))

    def write(self, force_x_n: float, force_y_n: float = 0.0) -> None:
        """Take the commanded force; this model is open loop and does not react to it."""
        self.last_force_n = (float(force_x_n), float(force_y_n))

    def end_trial(self) -> None:
        """Finish the trial; its truth stays available until the next one starts."""
        self._x1 = self._v1 = None
        self._info = None

    def close(self) -> None:
        """Release the trial arrays; safe to call twice."""
        self.end_trial()
        self._closed = True
