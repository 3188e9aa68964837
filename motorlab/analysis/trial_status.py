"""A resonance trial's validity status, decided from what its file records (pure).

:func:`catch_trial_status` is the one rule; the batch analysis applies it to every trial it
reads, and the task's export view to every trial it writes, so the two always agree.  In the
order checked (the first that applies is the trial's status):

- ``dropped``: the file's events hold an ``abort``;
- ``catch_not_applied`` (catch trials): the file records no switch time, or another than its
  seating's protocol (to half a tick); no ``switch`` event; or the samples' ``system`` code does
  not turn to the catch system at the switch tick (to half a tick);
- ``force_saturated``: the safety guard held the commanded force below the task's for at least
  ``validity.saturated_s`` in total: the ticks where the commanded x force is smaller in size
  than the virtual system's while the envelope is fully up and the guard has not tripped (the
  force limit cut it, or the step bound slewed it), or the file's recorded
  ``force_saturated_ticks`` when that is more, over the haptic rate;
- ``no_movement``: the RMS of the hand position about its mean over the analysed window is
  below ``validity.no_movement_rms_m`` (catch trials: from the start of the L0 window to the
  end, the part the fits read; learning and wash-out trials: the whole trial).  A window
  holding NaN is left to the measurement, which calls the trial ``not_analysable``.

Statuses of trials that cannot be read or measured at all (``unreadable``, ``inconsistent``,
``not_analysable``, a missing file's ``dropped``) are the batch analysis' own: it never gets
that far with them.
"""

from __future__ import annotations

import math

import numpy as np

from motorlab.analysis.settings import L0_SPAN_S, SeatingSettings
from motorlab.analysis.validity import (
    DROPPED,
    TrialStatus,
    ValidityRule,
    guard_held_ticks,
    recorded_held_ticks,
    saturation_status,
)
from motorlab.protocol.models import UNMEASURABLE_STATUSES, ResonanceValidity
from motorlab.recording import Phase
from motorlab.recording.trialmeta import TrialMeta

__all__ = ["catch_trial_status", "validity_rule"]

NO_MOVEMENT = "no_movement"
CATCH_NOT_APPLIED = "catch_not_applied"
UNREADABLE = "unreadable"
INCONSISTENT = "inconsistent"
NOT_ANALYSABLE = "not_analysable"


def validity_rule(validity: ResonanceValidity) -> ValidityRule:
    """The analysis' :class:`~motorlab.analysis.validity.ValidityRule` of a protocol's
    ``validity`` section: its chosen statuses, and every status nothing can be measured on."""
    return validity.rule(always=tuple(UNMEASURABLE_STATUSES))


def _switch_status(meta: TrialMeta, samples, events, settings: SeatingSettings | None):
    if meta.switch_time_s is None:
        return "the file records no catch switch time"
    half_tick = 0.5 / meta.rate_hz
    if settings is not None and abs(meta.switch_time_s - settings.switch_time_s) > half_tick:
        return (
            f"the file switches at {meta.switch_time_s:g} s, the protocol's seating "
            f"{settings.seating} at {settings.switch_time_s:g} s"
        )
    if not any(e.get("type") == "switch" for e in events):
        return "no switch event recorded"
    if samples.dtype.names and "system" in samples.dtype.names and len(samples):
        switched = np.asarray(samples["system"]) != 0
        first = int(switched.argmax())  # the first True (0 when there is none)
        if not switched[first]:
            return "the samples stay on the first system"
        at_s = float(samples["t_s"][first])
        if abs(at_s - meta.switch_time_s) > half_tick:
            return f"the samples switch at {at_s:g} s, not at {meta.switch_time_s:g} s"
    return None


def _saturated_ticks(meta: TrialMeta, samples) -> int:
    """The ticks of :func:`~motorlab.analysis.validity.guard_held_ticks`: the virtual system's
    x force (``force_n``) asked, the commanded one (``force_cmd_n``) sent."""
    recorded = recorded_held_ticks(meta.extra)
    names = samples.dtype.names or ()
    if not all(n in names for n in ("force_n", "force_cmd_n", "envelope", "phase")):
        return recorded
    asked = np.asarray(samples["force_n"], dtype=float)
    sent = np.asarray(samples["force_cmd_n"], dtype=float)
    # A tick that sent the force asked is never held back, so only the others (the fades and
    # the held ticks: 74 of a 10,000-tick trial of the shipped protocol) are tested: the same
    # count in about half the time.
    ticks = np.flatnonzero(sent != asked)
    return guard_held_ticks(
        np.abs(asked[ticks]),
        np.abs(sent[ticks]),
        samples["envelope"][ticks],
        ramping=np.asarray(samples["phase"])[ticks] == Phase.RAMP_DOWN,
        recorded=recorded,
    )


def _excursion_m(meta: TrialMeta, samples, settings: SeatingSettings | None) -> float:
    """RMS of x1 about its mean over the analysed window (NaN: no samples, or not finite)."""
    t = np.asarray(samples["t_s"], dtype=float)
    x = np.asarray(samples["x1_m"], dtype=float)
    if meta.kind == "catch" and meta.switch_time_s is not None:
        start = (
            settings.l0_window_s[0]
            if settings is not None
            else max(0.0, meta.switch_time_s - L0_SPAN_S)
        )
        x = x[t >= start - 1e-12]
    if x.size == 0 or not np.all(np.isfinite(x)):
        return math.nan
    return float(np.std(x))


def catch_trial_status(
    meta: TrialMeta,
    samples: np.ndarray,
    events: list,
    *,
    settings: SeatingSettings | None,
    validity: ResonanceValidity,
) -> TrialStatus:
    """The validity status of one recorded resonance trial (the module docstring has the rule).

    Parameters
    ----------
    meta : TrialMeta
        The file's trial metadata.
    samples : numpy.ndarray
        The file's samples (``t_s``, ``x1_m`` and, when recorded, ``system``).
    events : list of dict
        The file's events.
    settings : SeatingSettings or None, keyword-only
        The seating's protocol numbers; None (a seating the protocol lacks) checks the switch
        against the file's own switch time.
    validity : ResonanceValidity, keyword-only
        The protocol's ``validity`` section (its thresholds).

    Returns
    -------
    TrialStatus
        ``valid``, or the first status that applies with its reason in one line.
    """
    if any(e.get("type") == "abort" for e in events):
        return TrialStatus(DROPPED, "trial was aborted")
    if meta.kind == "catch":
        why = _switch_status(meta, samples, events, settings)
        if why is not None:
            return TrialStatus(CATCH_NOT_APPLIED, why)
    saturated = saturation_status(
        _saturated_ticks(meta, samples), meta.rate_hz, validity.saturated_s, "the task's"
    )
    if saturated is not None:
        return saturated
    rms = _excursion_m(meta, samples, settings)
    if rms < validity.no_movement_rms_m:  # False for NaN: the measurement decides
        return TrialStatus(
            NO_MOVEMENT,
            f"the hand moved {rms * 1e3:.2g} mm RMS in the analysed window (the protocol's "
            f"least is {validity.no_movement_rms_m * 1e3:g} mm)",
        )
    return TrialStatus()
