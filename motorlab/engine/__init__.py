"""The engine room: virtual systems, their transfer functions, discretisation, families.

Importing this package needs only numpy; scipy and python-control are imported when a
transfer function or a simulation is first asked for.
"""

from motorlab.engine.families import (
    EquivalenceReport,
    check_equivalence,
    impedance_family,
    position_family,
    require_equivalent,
)
from motorlab.engine.simulate import METHODS, SimulationResult, Simulator, simulate
from motorlab.engine.system import IMPEDANCE_PEAK_ZETA_LIMIT, VirtualSystem

__all__ = [
    "IMPEDANCE_PEAK_ZETA_LIMIT",
    "METHODS",
    "EquivalenceReport",
    "SimulationResult",
    "Simulator",
    "VirtualSystem",
    "check_equivalence",
    "impedance_family",
    "position_family",
    "require_equivalent",
    "simulate",
]
