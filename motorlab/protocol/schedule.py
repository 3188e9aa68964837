"""Compile a protocol into the deterministic plan of one participant's session.

Everything random (the order of levels within each catch block, the seating order when it is
counterbalanced) is drawn from a generator seeded by the protocol seed, the participant id, the
seating and the user's seed, so the same inputs always give the same plan, and the plan is
written down before the session starts.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from motorlab import limits
from motorlab.errors import ProtocolError
from motorlab.protocol.models import Protocol, Seating

KINDS = ("learning", "catch", "washout")


def stable_hash(text: str) -> int:
    """A 64-bit integer from ``text`` that does not change between runs or machines."""
    return int.from_bytes(hashlib.sha256(text.encode("utf-8")).digest()[:8], "little")


#: Seeds are integers ``0 <= seed < SEED_LIMIT``: a protocol's own ``seed`` (the protocol
#: models' bound) and a user's ``--seed`` alike.
SEED_LIMIT = 2**63


def check_seed(seed, name: str = "seed", *, error: type[Exception] = ProtocolError) -> int:
    """``seed`` as an int if it is an integer ``0 <= seed < 2**63`` (:data:`SEED_LIMIT`);
    else ``error`` with a one-line message that starts with ``name``."""
    ok = isinstance(seed, int | np.integer) and not isinstance(seed, bool)
    if not ok or not 0 <= int(seed) < SEED_LIMIT:
        shown = repr(seed)
        if len(shown) > 40:
            shown = f"{shown[:40]}... ({len(shown)} characters)"
        raise error(f"{name}: expected a non-negative integer below 2**63, found {shown}")
    return int(seed)


def session_rng(
    protocol_seed: int, participant: str, seating: str, seed: int = 0, purpose: str = "schedule"
) -> np.random.Generator:
    """The generator for one purpose of one participant's seating.

    Seeded by a :class:`numpy.random.SeedSequence` over the protocol seed, stable hashes of the
    participant id, the seating id and the purpose, and the user's seed.

    Raises
    ------
    ProtocolError
        ``seed`` is not an integer ``0 <= seed < 2**63`` (:func:`check_seed`).
    """
    check_seed(seed)
    entropy = [
        int(protocol_seed),
        stable_hash(participant),
        stable_hash(seating),
        int(seed),
        stable_hash(purpose),
    ]
    return np.random.default_rng(np.random.SeedSequence(entropy))


def check_participant_id(participant: str) -> None:
    """Refuse a participant id that is not 1-64 letters, digits or dashes (it names folders)."""
    if not re.fullmatch(r"[A-Za-z0-9-]{1,64}", participant or ""):
        raise ProtocolError(
            f"participant id {participant!r}: expected 1-64 letters, digits or dashes"
        )


def participant_number(participant: str) -> int:
    """The number a participant id ends with (``"P07"`` -> 7), used for counterbalancing."""
    match = re.search(r"(\d+)$", participant)
    if not match:
        raise ProtocolError(
            f"participant '{participant}': a latin_square seating order needs ids ending in a "
            "number (e.g. P01, P02, ...)"
        )
    return int(match.group(1))


def williams_square(n: int) -> list[list[int]]:
    """Rows of a Williams (balanced) Latin square of ``n`` conditions.

    Each condition appears once per row and once per column, and for even ``n`` each condition
    follows every other exactly once; odd ``n`` needs the square and its mirror (2n rows).
    """
    if n < 1:
        raise ProtocolError("a Latin square needs at least one condition")
    first = [0]
    lo, hi = 1, n - 1
    for j in range(1, n):
        if j % 2:
            first.append(lo)
            lo += 1
        else:
            first.append(hi)
            hi -= 1
    rows = [[(c + r) % n for c in first] for r in range(n)]
    if n % 2:
        rows += [list(reversed(row)) for row in rows]
    return rows


def seating_order(protocol: Protocol, participant: str) -> tuple[str, ...]:
    """The order in which ``participant`` does the seatings (day 1 first)."""
    ids = protocol.seating_ids
    mode = protocol.seating_order
    if mode.mode == "fixed":
        return tuple(mode.order) if mode.order else ids
    rows = williams_square(len(ids))
    row = rows[(participant_number(participant) - 1) % len(rows)]
    return tuple(ids[i] for i in row)


@dataclass(frozen=True)
class PlannedTrial:
    """One trial of a plan.

    ``systems`` are system names in the order they are felt: one for learning and wash-out
    trials, (start, catch) for catch trials.  ``level`` is the catch system (None otherwise).
    """

    kind: str
    systems: tuple[str, ...]
    duration_s: float
    switch_time_s: float | None = None
    feedback: bool = False
    block: int | None = None
    position: int | None = None

    @property
    def level(self) -> str | None:
        return self.systems[-1] if self.kind == "catch" else None


@dataclass(frozen=True)
class SessionPlan:
    """The deterministic plan of one participant's seating.

    ``learning`` holds the initial learning trials; the criterion may add
    ``extension_trials`` more at a time (up to ``max_extensions`` times), each a copy of
    ``learning[0]``.  ``catch`` holds the catch blocks with their wash-out trials between them.
    Run numbers are given at run time, in the order trials are done.
    """

    protocol: str
    protocol_sha256: str
    participant: str
    seating: str
    seed: int
    day: int
    order_mode: str
    seating_order: tuple[str, ...]
    learning: tuple[PlannedTrial, ...]
    extension_trials: int
    max_extensions: int
    catch: tuple[PlannedTrial, ...]
    block_orders: tuple[tuple[str, ...], ...]
    rates_hz: dict = field(default_factory=dict)

    @property
    def first_day(self) -> bool:
        return self.day == 1

    @property
    def n_catch(self) -> int:
        return sum(t.kind == "catch" for t in self.catch)

    def to_dict(self) -> dict:
        """A JSON-ready dict (the schedule written into the manifest and every trial file)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> SessionPlan:
        def trials(items):
            return tuple(PlannedTrial(**{**t, "systems": tuple(t["systems"])}) for t in items)

        return cls(
            **{
                **data,
                "seating_order": tuple(data["seating_order"]),
                "learning": trials(data["learning"]),
                "catch": trials(data["catch"]),
                "block_orders": tuple(tuple(b) for b in data["block_orders"]),
            }
        )


def compile_schedule(
    protocol: Protocol, participant: str, seating: str, *, seed: int = 0, blocks: int | None = None
) -> SessionPlan:
    """Plan ``participant``'s session of ``seating``.

    Parameters
    ----------
    protocol
        A loaded protocol.
    participant
        Pseudonymous participant id (letters, digits, dashes).
    seating
        Seating id.
    seed
        The user's seed, combined with the protocol seed and the ids.
    blocks
        Number of catch blocks, overriding the protocol (e.g. a shortened demo).

    Returns
    -------
    SessionPlan
        Learning trials (40 on the participant's first day, 20 on later days in the reference
        protocol), then the catch blocks, each a random permutation of the seating's levels,
        with wash-out trials between blocks.
    """
    if not isinstance(protocol, Protocol):
        raise ProtocolError(
            f"protocol '{getattr(protocol, 'name', '?')}' is a "
            f"{getattr(protocol, 'task', 'non-resonance')} protocol; its own task plans it"
        )
    check_participant_id(participant)
    seat: Seating = protocol.seating(seating)
    order = seating_order(protocol, participant)
    day = order.index(seat.id) + 1
    s = seat.settings
    learn = s.learning
    n_learning = learn.trials_first_day if day == 1 else learn.trials_later_days
    learning_trial = PlannedTrial(
        kind="learning",
        systems=(s.learning_system,),
        duration_s=learn.trial_duration_s,
        feedback=learn.feedback,
    )
    rng = session_rng(protocol.seed, participant, seat.id, seed, "catch-blocks")
    n_blocks = s.catch.blocks if blocks is None else int(blocks)
    if not 1 <= n_blocks <= limits.MAX_TRIALS_PER_SESSION:
        raise ProtocolError(
            f"blocks: expected 1 to {limits.MAX_TRIALS_PER_SESSION} catch blocks, found {n_blocks}"
        )
    longest = (
        n_learning
        + learn.extension_trials * learn.max_extensions
        + n_blocks * len(seat.levels)
        + (n_blocks - 1) * s.catch.washout.trials
    )
    if longest > limits.MAX_TRIALS_PER_SESSION:
        raise ProtocolError(
            f"blocks: {n_blocks} catch blocks make a session of up to {longest} trials, more "
            f"than the {limits.MAX_TRIALS_PER_SESSION} run numbers of one session"
        )
    wash = s.catch.washout
    catch: list[PlannedTrial] = []
    block_orders = []
    for b in range(n_blocks):
        if b > 0:
            catch += [
                PlannedTrial(
                    kind="washout",
                    systems=(s.washout_system,),
                    duration_s=wash.duration_s,
                    feedback=wash.feedback,
                    block=b,
                )
            ] * wash.trials
        perm = tuple(seat.levels[i] for i in rng.permutation(len(seat.levels)))
        block_orders.append(perm)
        catch += [
            PlannedTrial(
                kind="catch",
                systems=(s.catch_start_system, level),
                duration_s=s.catch.trial_duration_s,
                switch_time_s=s.catch.switch_time_s,
                feedback=False,
                block=b + 1,
                position=p + 1,
            )
            for p, level in enumerate(perm)
        ]
    return SessionPlan(
        protocol=protocol.name,
        protocol_sha256=protocol.sha256,
        participant=participant,
        seating=seat.id,
        seed=int(seed),
        day=day,
        order_mode=protocol.seating_order.mode,
        seating_order=order,
        learning=(learning_trial,) * n_learning,
        extension_trials=learn.extension_trials,
        max_extensions=learn.max_extensions,
        catch=tuple(catch),
        block_orders=tuple(block_orders),
        rates_hz={"haptic": s.rates.haptic_hz, "display": s.rates.display_hz},
    )


@dataclass(frozen=True)
class CriterionDecision:
    """What to do after the learning trials so far.

    ``action`` is ``"continue"`` (planned trials remain), ``"extend"`` (add ``extend_by``
    trials), ``"met"`` or ``"capped"`` (criterion not met, no extension left: go on to the
    catch session and record it).
    """

    action: str
    within: int
    window: int
    extend_by: int = 0

    @property
    def done(self) -> bool:
        return self.action in ("met", "capped")


def evaluate_criterion(
    within: Sequence[bool],
    *,
    planned: int,
    extensions_done: int,
    window: int,
    required: int,
    extension_trials: int,
    max_extensions: int,
) -> CriterionDecision:
    """Decide, after a learning trial, whether learning goes on, is extended, or is over.

    Parameters
    ----------
    within
        For every learning trial done so far, whether its excitation frequency was within the
        tolerance of the target.
    planned
        Learning trials planned so far (initial plus extensions already granted).
    extensions_done
        Extensions already granted.
    window, required
        At least ``required`` of the last ``window`` trials must be within tolerance.
    extension_trials, max_extensions
        Size of one extension and the cap on how many there may be.
    """
    done = len(within)
    recent = sum(bool(v) for v in list(within)[-window:])
    if done < planned:
        return CriterionDecision("continue", recent, window)
    if done >= window and recent >= required:
        return CriterionDecision("met", recent, window)
    if extensions_done < max_extensions:
        return CriterionDecision("extend", recent, window, extend_by=extension_trials)
    return CriterionDecision("capped", recent, window)


class LearningTracker:
    """Follows the learning trials of one session and applies the criterion after each."""

    def __init__(self, plan: SessionPlan, *, window: int, required: int) -> None:
        self.initial = len(plan.learning)
        self.planned = self.initial
        self.extension_trials = plan.extension_trials
        self.max_extensions = plan.max_extensions
        self.window = window
        self.required = required
        self.within: list[bool] = []
        self.extensions = 0
        self.decisions: list[CriterionDecision] = []

    def record(self, within: bool) -> CriterionDecision:
        """Record one learning trial's verdict and return the decision that follows it."""
        self.within.append(bool(within))
        decision = evaluate_criterion(
            self.within,
            planned=self.planned,
            extensions_done=self.extensions,
            window=self.window,
            required=self.required,
            extension_trials=self.extension_trials,
            max_extensions=self.max_extensions,
        )
        if decision.action == "extend":
            self.extensions += 1
            self.planned += decision.extend_by
        self.decisions.append(decision)
        return decision

    @property
    def done(self) -> bool:
        return bool(self.decisions) and self.decisions[-1].done
