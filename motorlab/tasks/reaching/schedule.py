"""Compile a reaching protocol into the deterministic trial list of one participant.

Two things are random, each drawn from its own generator seeded (like the resonance schedule)
by the protocol seed, the participant id, the phase name, the user's seed and the purpose:

- target directions: every phase is cut into cycles of N trials (N directions) and each cycle
  visits every direction once, in a random order; a phase whose length is not a multiple of N
  ends with a partial cycle of distinct directions;
- catch trials given by ``probability``: each trial of the phase that is not at a fixed
  ``positions`` entry is, independently, a catch trial of the first type whose cumulative
  probability exceeds one uniform draw.

One generator per phase and purpose means that lengthening one phase leaves every other
phase's directions and catch trials as they were.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from motorlab.errors import ProtocolError
from motorlab.protocol.schedule import check_participant_id, session_rng
from motorlab.tasks.reaching.protocol import Perturbation, Phase, ReachingProtocol

Matrix2 = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True)
class PlannedPerturbation:
    """A phase's perturbation: ``kind`` none, curl (``B_n_s_per_m``, F = B v) or rotation."""

    kind: str
    B_n_s_per_m: Matrix2 | None = None
    angle_deg: float | None = None

    @classmethod
    def of(cls, p: Perturbation) -> PlannedPerturbation:
        return cls(kind=p.kind, B_n_s_per_m=p.matrix_n_s_per_m, angle_deg=p.angle_deg)


@dataclass(frozen=True)
class PlannedChannel:
    """The walls of a force channel to the target."""

    stiffness_n_per_m: float
    damping_n_s_per_m: float


@dataclass(frozen=True)
class ReachTrial:
    """One reach.

    ``perturbation`` is the phase's; ``catch`` says what replaces it on this trial: None (the
    perturbation as declared), ``"channel"`` (a force channel, ``channel`` holds its walls),
    ``"null"`` (no perturbation) or ``"clamp"`` (the cursor moves straight to the target).
    Every trial of an ``error_clamp`` phase is a channel or clamp trial.
    """

    phase: str
    phase_kind: str
    index_in_phase: int
    direction_deg: float
    perturbation: PlannedPerturbation
    catch: str | None = None
    channel: PlannedChannel | None = None

    @property
    def rendered(self) -> str:
        """What the trial applies: ``channel``, ``clamp``, ``none``, ``curl`` or ``rotation``."""
        if self.catch == "null":
            return "none"
        return self.catch or self.perturbation.kind


@dataclass(frozen=True)
class ReachingPlan:
    """The deterministic trial list of one participant (run numbers are given at run time)."""

    protocol: str
    protocol_sha256: str
    participant: str
    seed: int
    directions_deg: tuple[float, ...]
    trials: tuple[ReachTrial, ...]
    rates_hz: dict = field(default_factory=dict)
    task: str = "reaching"

    def phase_trials(self, name: str) -> tuple[ReachTrial, ...]:
        return tuple(t for t in self.trials if t.phase == name)

    def to_dict(self) -> dict:
        """A JSON-ready dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> ReachingPlan:
        def matrix(m):
            return None if m is None else (tuple(m[0]), tuple(m[1]))

        def trial(t: dict) -> ReachTrial:
            p = t["perturbation"]
            return ReachTrial(
                **{
                    **t,
                    "perturbation": PlannedPerturbation(
                        **{**p, "B_n_s_per_m": matrix(p["B_n_s_per_m"])}
                    ),
                    "channel": None if t["channel"] is None else PlannedChannel(**t["channel"]),
                }
            )

        return cls(
            **{
                **data,
                "directions_deg": tuple(data["directions_deg"]),
                "trials": tuple(trial(t) for t in data["trials"]),
            }
        )


def balanced_directions(n_trials: int, n_directions: int, rng: np.random.Generator) -> list[int]:
    """Direction indices for ``n_trials`` trials: every cycle of ``n_directions`` is a permutation.

    A trailing partial cycle holds distinct directions (the first of one more permutation).
    """
    out: list[int] = []
    while len(out) < n_trials:
        out.extend(int(i) for i in rng.permutation(n_directions))
    return out[:n_trials]


def _catch_types(phase: Phase, rng: np.random.Generator) -> list[tuple[str | None, int | None]]:
    """For each trial of ``phase``: (catch type or None, index of its catch entry or None)."""
    if phase.kind == "error_clamp":
        return [(phase.clamp.type, None)] * phase.trials  # type: ignore[union-attr]
    chosen: list[tuple[str | None, int | None]] = [(None, None)] * phase.trials
    fixed = set()
    for j, c in enumerate(phase.catch):
        for pos in c.positions or ():
            chosen[pos - 1] = (c.type, j)
            fixed.add(pos - 1)
    by_chance = [(j, c) for j, c in enumerate(phase.catch) if c.probability is not None]
    if by_chance:
        # One draw per trial, fixed positions included, so that the draws of trial k do not
        # depend on where the fixed catch trials are.
        draws = rng.random(phase.trials)
        for k in range(phase.trials):
            if k in fixed:
                continue
            edge = 0.0
            for j, c in by_chance:
                edge += c.probability  # type: ignore[operator]
                if draws[k] < edge:
                    chosen[k] = (c.type, j)
                    break
    return chosen


def compile_reaching_schedule(
    protocol: ReachingProtocol, participant: str, *, seed: int = 0
) -> ReachingPlan:
    """Plan every reach of ``participant``.

    Parameters
    ----------
    protocol
        A loaded reaching protocol (``load_protocol(path, task="reaching")``).
    participant
        Pseudonymous participant id (letters, digits, dashes).
    seed
        The user's seed, combined with the protocol seed and the ids.

    Returns
    -------
    ReachingPlan
        The phases' trials in order, each with its phase, 1-based index in the phase, target
        direction (deg), perturbation and catch type.  Same inputs, same plan.
    """
    if not isinstance(protocol, ReachingProtocol):
        raise ProtocolError(
            f"protocol '{protocol.name}' is a {protocol.task} protocol; its own task plans it"
        )
    check_participant_id(participant)
    angles = protocol.targets.angles_deg
    trials: list[ReachTrial] = []
    for phase in protocol.phases:
        directions = balanced_directions(
            phase.trials,
            len(angles),
            session_rng(protocol.seed, participant, phase.name, seed, "reach-directions"),
        )
        catches = _catch_types(
            phase, session_rng(protocol.seed, participant, phase.name, seed, "reach-catch")
        )
        perturbation = PlannedPerturbation.of(phase.perturbation)
        for k in range(phase.trials):
            kind, j = catches[k]
            source = phase.clamp if j is None else phase.catch[j]
            channel = None
            if kind == "channel":
                channel = PlannedChannel(
                    stiffness_n_per_m=float(source.stiffness_n_per_m),  # type: ignore[union-attr,arg-type]
                    damping_n_s_per_m=float(source.damping_n_s_per_m),  # type: ignore[union-attr,arg-type]
                )
            trials.append(
                ReachTrial(
                    phase=phase.name,
                    phase_kind=phase.kind,
                    index_in_phase=k + 1,
                    direction_deg=angles[directions[k]],
                    perturbation=perturbation,
                    catch=kind,
                    channel=channel,
                )
            )
    return ReachingPlan(
        protocol=protocol.name,
        protocol_sha256=protocol.sha256,
        participant=participant,
        seed=int(seed),
        directions_deg=angles,
        trials=tuple(trials),
        rates_hz={"haptic": protocol.rates.haptic_hz, "display": protocol.rates.display_hz},
    )
