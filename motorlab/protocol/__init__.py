"""Protocols: YAML -> frozen, validated models; the schedule compilers and learning criterion.

A protocol's ``task:`` is ``resonance`` (the default) or ``reaching``; :func:`load_protocol`
returns a :class:`Protocol` or (with ``task="reaching"`` or ``None``) a
:class:`ReachingProtocol`, compiled by :func:`compile_schedule` and
:func:`compile_reaching_schedule` respectively.
"""

from motorlab.protocol.loader import TASKS, load_protocol, loads_protocol
from motorlab.protocol.models import FORMAT_VERSION, Protocol, ProtocolFile, Seating, SystemSpec
from motorlab.protocol.schedule import (
    CriterionDecision,
    LearningTracker,
    PlannedTrial,
    SessionPlan,
    compile_schedule,
    evaluate_criterion,
    participant_number,
    seating_order,
    session_rng,
    stable_hash,
    williams_square,
)

__all__ = [
    "FORMAT_VERSION",
    "TASKS",
    "CriterionDecision",
    "LearningTracker",
    "PlannedTrial",
    "Protocol",
    "ProtocolFile",
    "Seating",
    "SessionPlan",
    "SystemSpec",
    "compile_schedule",
    "evaluate_criterion",
    "load_protocol",
    "loads_protocol",
    "participant_number",
    "seating_order",
    "session_rng",
    "stable_hash",
    "williams_square",
]
