"""Per-trial measures of a tracking trial (pure): responses, gain matrices, error, noise floor.

From whole periods after the lead-in, the hand's Fourier coefficients at the excited
frequencies divided by the target's (:func:`motorlab.analysis.frequency_response`) give, for a
frequency on axis a, column a of the target-to-hand gain matrix at that frequency: the hand's x
and y response to the target's motion along a.  A planar target's x and y frequencies
interleave; the k-th x frequency and the k-th y frequency form pair k, whose two columns are
the 2x2 gain matrix M_k of Yang, Cowan & Haith (2021).  Its rotation angle is the angle of the
scaled rotation closest to it (:func:`matrix_angle_deg`).
"""

from __future__ import annotations

import math

import numpy as np

from motorlab.errors import AnalysisError

#: Columns of the per-frequency table (one row per trial and excited frequency).
FREQUENCY_COLUMNS = ("axis", "pair", "frequency_hz", "re_x", "im_x", "re_y", "im_y", "gain",
                     "phase_deg", "angle_deg")  # fmt: skip


def matrix_angle_deg(m: np.ndarray) -> float:
    """The rotation angle (deg, in (-90, 90]) of the scaled rotation closest to a complex 2x2
    gain matrix.

    A matrix h R(theta), h complex, has ``a = M11 + M22 = 2 h cos(theta)`` and ``b = M21 -
    M12 = 2 h sin(theta)``: the real 2x2 array of (Re, Im) of a and b has rank one and its
    leading left singular vector is (cos theta, sin theta).  For any matrix it is the
    least-squares direction.  Its sign (theta or theta + 180 deg, i.e. h or -h) is chosen so
    that the angle lies in (-90, 90]: the angle of a tracker that has not turned around.
    """
    m = np.asarray(m, dtype=complex)
    a, b = m[0, 0] + m[1, 1], m[1, 0] - m[0, 1]
    u, _, _ = np.linalg.svd(np.array([[a.real, a.imag], [b.real, b.imag]]))
    theta = math.degrees(math.atan2(u[1, 0], u[0, 0]))
    if theta > 90:
        theta -= 180
    elif theta <= -90:
        theta += 180
    return theta


def analysed_window(samples: np.ndarray, meta: dict) -> np.ndarray:
    """The rows of the whole periods after the lead-in (checked)."""
    rate = float(meta["rate_hz"])
    lead = round(float(meta["lead_in_s"]) * rate)
    period = round(float(meta["period_s"]) * rate)
    n = len(samples) - lead
    if period <= 0 or n < period:
        raise AnalysisError(f"trial has {len(samples)} ticks, expected the lead-in ({lead}) and "
                            f"at least one period ({period})")  # fmt: skip
    return samples[lead : lead + (n // period) * period]


def trial_measures(samples: np.ndarray, meta: dict) -> tuple[dict, list[dict]]:
    """One trial's summary (error, noise floor, mean angle) and its per-frequency rows."""
    from motorlab.analysis import frequency_response

    rate = float(meta["rate_hz"])
    w = analysed_window(samples, meta)
    hand = {"x": w["hand_x_m"], "y": w["hand_y_m"]}
    freqs = {"x": np.asarray(meta["x_frequencies_hz"], float),
             "y": np.asarray(meta["y_frequencies_hz"], float)}  # fmt: skip
    cols = {}
    rows = []
    for axis in ("x", "y"):
        if not freqs[axis].size:
            continue
        ref = w[f"target_{axis}_m"]
        cx = frequency_response(ref, hand["x"], rate_hz=rate, frequencies_hz=freqs[axis])
        cy = frequency_response(ref, hand["y"], rate_hz=rate, frequencies_hz=freqs[axis])
        cols[axis] = np.column_stack([cx, cy])
    planar = "y" in cols
    angles = []
    if planar:
        for k in range(min(len(cols["x"]), len(cols["y"]))):
            angles.append(matrix_angle_deg(np.column_stack([cols["x"][k], cols["y"][k]])))
    for axis, c in cols.items():
        own = 0 if axis == "x" else 1
        for k, f in enumerate(freqs[axis]):
            h = c[k, own]
            rows.append({"axis": axis, "pair": k + 1, "frequency_hz": float(f),
                         "re_x": c[k, 0].real, "im_x": c[k, 0].imag, "re_y": c[k, 1].real,
                         "im_y": c[k, 1].imag, "gain": abs(h),
                         "phase_deg": math.degrees(np.angle(h)),
                         "angle_deg": angles[k] if k < len(angles) else math.nan})  # fmt: skip
    error = np.stack([w["target_x_m"] - w["cursor_x_m"], w["target_y_m"] - w["cursor_y_m"]])
    rms = float(np.sqrt(np.mean(np.sum(error**2, axis=0))))
    summary = {
        "rms_error_m": rms,
        "unexcited_share": unexcited_share(error, rate, np.concatenate(list(freqs.values()))),
        "angle_deg": float(np.mean(angles)) if angles else math.nan,
        "gain": float(np.mean([r["gain"] for r in rows])),
    }
    return summary, rows


def unexcited_share(error: np.ndarray, rate_hz: float, frequencies_hz: np.ndarray) -> float:
    """Share of the error's power (both axes, the mean left out) at frequencies the target
    does not excite: the noise floor of the tracking error."""
    n = error.shape[1]
    power = np.sum(np.abs(np.fft.rfft(error - error.mean(axis=1, keepdims=True), axis=1)) ** 2,
                   axis=0)  # fmt: skip
    bins = np.rint(np.asarray(frequencies_hz) * n / rate_hz).astype(int)
    total = float(power[1:].sum())
    if total <= 0:
        return math.nan
    return float((total - power[bins].sum()) / total)


def coherence(columns: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Magnitude-squared coherence across trials per frequency.

    ``columns`` (trials, frequencies) are responses Y/X of one output to one target axis,
    ``target`` (trials, frequencies) the target's coefficients X (its amplitudes times the
    phase factors of each trial).  ``|sum Y X*|^2 / (sum |X|^2 sum |Y|^2)`` with Y = H X.
    """
    y = columns * target
    num = np.abs(np.sum(y * np.conj(target), axis=0)) ** 2
    den = np.sum(np.abs(target) ** 2, axis=0) * np.sum(np.abs(y) ** 2, axis=0)
    return np.where(den > 0, num / np.where(den > 0, den, 1), np.nan)
