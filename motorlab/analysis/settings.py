"""What the analysis, the power analysis and the report take from a protocol: one frozen value.

Every protocol-dependent number downstream of :mod:`motorlab.protocol` (the catch time, the L0
window, trial durations, rates, the learning criterion) comes from a :class:`SeatingSettings`
built here by :func:`seating_settings`, never from a default restated in a signature. The
functions of :mod:`motorlab.analysis` take these numbers as required keyword arguments.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from motorlab.errors import AnalysisError

__all__ = ["L0_SPAN_S", "SeatingSettings", "seating_settings", "study_settings"]

#: L0 is the mean frequency over this many seconds before the catch (the source's 8-10 s for
#: its catch at 10 s). An analysis choice, not a protocol field: the window follows the catch.
L0_SPAN_S = 2.0


@dataclass(frozen=True)
class SeatingSettings:
    """The protocol's numbers for one seating, as the analysis uses them.

    Attributes
    ----------
    seating : str
        Seating id.
    switch_time_s : float
        Time of the catch in a catch trial, s from the trial start.
    catch_duration_s : float
        Length of a catch trial, s.
    l0_window_s : (float, float)
        ``[switch_time_s - L0_SPAN_S, switch_time_s)``: L0 is the mean ridge over it.
    learning_duration_s, washout_duration_s : float
        Lengths of learning and wash-out trials, s.
    haptic_hz, display_hz : float
        The protocol's rates, Hz (trials are recorded at ``haptic_hz``).
    tolerance : float
        Learning criterion: relative band around the target counted as "within".
    window, required : int
        Learning criterion: at least ``required`` of the last ``window`` trials within.
    target : str
        Which resonance the learning verdict compares with (``fn``, ``fd``, ``position_peak``).
    catch_blocks : int
        Catch blocks: repetitions of every level.
    start_system : str
        The system before the catch.
    learning_system, washout_system : str
        The systems of the learning and wash-out trials.
    levels : tuple of str
        The catch systems, in protocol order.
    """

    seating: str
    switch_time_s: float
    catch_duration_s: float
    l0_window_s: tuple[float, float]
    learning_duration_s: float
    washout_duration_s: float
    haptic_hz: float
    display_hz: float
    tolerance: float
    window: int
    required: int
    target: str
    catch_blocks: int
    start_system: str
    learning_system: str
    washout_system: str
    levels: tuple[str, ...]

    def to_dict(self) -> dict:
        """A JSON-ready dict (``analysis.json`` records one per seating)."""
        out = asdict(self)
        out["l0_window_s"] = list(self.l0_window_s)
        out["levels"] = list(self.levels)
        return out


def seating_settings(protocol, seating_id: str) -> SeatingSettings:
    """Build the :class:`SeatingSettings` of one seating of a loaded protocol.

    Raises
    ------
    ProtocolError
        The protocol has no such seating.
    AnalysisError
        The catch is so early that the trial holds no time before it.
    """
    seating = protocol.seating(seating_id)
    s = seating.settings
    switch = float(s.catch.switch_time_s)
    if switch <= 0:
        raise AnalysisError(
            f"seating {seating_id}: expected a catch after the trial start, found switch at "
            f"{switch:g} s"
        )
    crit = s.learning.criterion
    return SeatingSettings(
        seating=str(seating_id),
        switch_time_s=switch,
        catch_duration_s=float(s.catch.trial_duration_s),
        l0_window_s=(max(0.0, switch - L0_SPAN_S), switch),
        learning_duration_s=float(s.learning.trial_duration_s),
        washout_duration_s=float(s.catch.washout.duration_s),
        haptic_hz=float(s.rates.haptic_hz),
        display_hz=float(s.rates.display_hz),
        tolerance=float(crit.tolerance),
        window=int(crit.window),
        required=int(crit.required),
        target=str(crit.target),
        catch_blocks=int(s.catch.blocks),
        start_system=s.catch_start_system,
        learning_system=s.learning_system,
        washout_system=s.washout_system,
        levels=tuple(seating.levels),
    )


def study_settings(protocol) -> dict[str, SeatingSettings]:
    """``{seating id: SeatingSettings}`` for every seating of the protocol, in protocol order."""
    return {sid: seating_settings(protocol, sid) for sid in protocol.seating_ids}
