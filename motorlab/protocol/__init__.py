"""Protocols: YAML -> frozen, validated models; the schedule compilers and learning criterion.

:func:`load_protocol` reads a resonance protocol (the task whose models live here) into a
:class:`Protocol`, compiled by :func:`compile_schedule`.  A protocol of any installed task is
read by :func:`motorlab.tasks.load_protocol`; the parsing, bounds and located errors every task
shares are in :mod:`motorlab.protocol.document`, the checks they share in
:mod:`motorlab.protocol.checks`.
"""

from motorlab.protocol.loader import load_protocol, loads_protocol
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
