"""The crossover-model fit of a block of tracking trials, with bootstrap intervals.

The model is the simulated tracker's structure (McRuer & Jex 1967's crossover model in a
loop, a delayed feedforward of the target and a compensating rotation):

    H(f) = (I + C R(-psi) P(f))^-1 C R(-psi),  C = wc e^{-s tau} / s

with the plant P known from the protocol.  The simulated tracker's optional feedforward of the
target (F = g e^{-s tau}, added to C in the numerator) is left out of the fit: from the target
alone it is nearly confounded with the crossover gain and delay (a tracker of wc 2.6 rad/s,
tau 144 ms and g 0.3 is matched as well by wc 4.2 rad/s, tau 61 ms and g -0.16).  The rational parts (the integrator 1/s and a
``system`` plant's X2/X1) are python-control's ``frequency_response``; the delay is the exact
factor e^{-j 2 pi f tau} (a Pade approximation would bend the phase at the highest
frequencies, which is where the delay is seen).  Fitted by least squares on the block's mean
response, each frequency's column weighted by the inverse of its size (so the small high-
frequency responses count as much as the large low ones); psi only for a planar target.
Bootstrap intervals resample the block's trials with replacement and refit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Starting grid of the fit (the delay's phase wraps, so one start is not enough).
DELAYS_S = (0.05, 0.1, 0.15, 0.2, 0.3, 0.45)
CROSSOVERS_RAD_S = (1.0, 2.5, 5.0)


@dataclass(frozen=True)
class BlockData:
    """A block's responses: per trial, for every excited frequency, the hand's (x, y)
    response to the target axis the frequency drives."""

    frequencies_hz: np.ndarray  # (n,)
    axes: np.ndarray  # (n,) 0 for x, 1 for y
    columns: np.ndarray  # (trials, n, 2) complex
    plant: dict


def _integrator(f: np.ndarray) -> np.ndarray:
    import control

    from motorlab.tasks.tracking.signals import control_response

    return control_response(control.tf([1.0], [1.0, 0.0]), f)


def model_columns(params, f, axes, inv_s, plant_p, planar: bool) -> np.ndarray:
    """The model's (n, 2) columns at the frequencies ``f`` for ``params`` (log wc, tau, g, psi)."""
    wc, tau, g = math.exp(params[0]), params[1], params[2]
    psi = math.radians(params[3]) if planar else 0.0
    delay = np.exp(-2j * np.pi * f * tau)
    c = wc * inv_s * delay
    ff = g * delay
    r = np.array([[math.cos(psi), math.sin(psi)], [-math.sin(psi), math.cos(psi)]])
    loop = np.eye(2) + c[:, None, None] * (r @ plant_p)
    h = np.linalg.solve(loop, (c + ff)[:, None, None] * r)
    return h[np.arange(f.size), :, axes]


def _fit_mean(mean: np.ndarray, data: BlockData, starts, inv_s, plant_p, planar: bool):
    from scipy.optimize import least_squares

    f, axes = data.frequencies_hz, data.axes
    weight = 1.0 / np.maximum(np.abs(mean[np.arange(f.size), axes]), 1e-6)

    def residual(p):
        d = (model_columns(p, f, axes, inv_s, plant_p, planar) - mean) * weight[:, None]
        return np.concatenate([d.real.ravel(), d.imag.ravel()])

    lo, hi = [-5.0, 0.0, -1e-9, -180.0], [5.0, 1.5, 1e-9, 180.0]
    if not planar:
        lo[3], hi[3] = -1e-9, 1e-9
    # the grid's best two starts (the delay's phase wraps: local minima elsewhere)
    ranked = sorted(starts, key=lambda p: float(np.sum(residual(p) ** 2)))[:2]
    best = None
    for start in ranked:
        res = least_squares(residual, start, bounds=(lo, hi), x_scale=[1, 0.1, 1, 10])
        if best is None or res.cost < best.cost:
            best = res
    return best


def fit_block(data: BlockData, *, bootstrap: int = 100, seed: int = 0) -> dict:
    """Crossover gain (rad/s), delay (s) and compensation angle (deg, planar targets) of a
    block, with 95 % percentile bootstrap intervals over its trials (the feedforward gain is
    held at 0)."""
    from motorlab.tasks.tracking.signals import plant_response

    plant = plant_model(data.plant)
    f = data.frequencies_hz
    inv_s = _integrator(f)
    plant_p = plant_response(plant, f)
    planar = bool(np.any(data.axes == 1))
    mean = data.columns.mean(axis=0)
    psi0 = 0.0
    if planar:
        from motorlab.tasks.tracking.measures import matrix_angle_deg

        k = int(np.sum(data.axes == 1))
        xs, ys = np.flatnonzero(data.axes == 0), np.flatnonzero(data.axes == 1)
        psi0 = -float(np.mean([matrix_angle_deg(np.column_stack([mean[xs[i]], mean[ys[i]]]))
                               for i in range(k)]))  # fmt: skip
    starts = [[math.log(w), t, 0.0, psi0] for t in DELAYS_S for w in CROSSOVERS_RAD_S]
    # the feedforward gain (params[2]) is held at 0: see the module's notes
    best = _fit_mean(mean, data, starts, inv_s, plant_p, planar)
    names = ("crossover_rad_s", "delay_s", "compensation_deg")
    point = [math.exp(best.x[0]), best.x[1], best.x[3] if planar else math.nan]
    out = dict(zip(names, point, strict=True))
    out["feedforward_gain"] = 0.0  # held: see the module's notes
    fitted = model_columns(best.x, f, data.axes, inv_s, plant_p, planar)
    out["fit_rms_rel"] = float(np.sqrt(np.mean(np.abs(fitted - mean) ** 2))
                               / np.sqrt(np.mean(np.abs(mean) ** 2)))  # fmt: skip
    n = data.columns.shape[0]
    draws = []
    if bootstrap > 0 and n >= 2:
        rng = np.random.default_rng(seed)
        for _ in range(bootstrap):
            pick = rng.integers(0, n, n)
            res = _fit_mean(data.columns[pick].mean(axis=0), data, [best.x], inv_s, plant_p,
                            planar)  # fmt: skip
            draws.append([math.exp(res.x[0]), res.x[1], res.x[3]])
    arr = np.asarray(draws) if draws else np.full((1, 3), np.nan)
    for j, name in enumerate(names):
        lo, hi = (np.percentile(arr[:, j], [2.5, 97.5]) if draws and (planar or j < 2)
                  else (math.nan, math.nan))  # fmt: skip
        out[f"{name}_lo"], out[f"{name}_hi"] = float(lo), float(hi)
    out["trials"] = n
    return out


def model_response(fit: dict, plant: dict, frequencies_hz, axes) -> np.ndarray:
    """The fitted model's (n, 2) columns (for the report's Bode plots); a fit without a
    compensation angle (NaN) is of a target on one axis."""
    from motorlab.tasks.tracking.signals import plant_response

    f = np.asarray(frequencies_hz, float)
    planar = not math.isnan(fit["compensation_deg"])
    psi = fit["compensation_deg"] if planar else 0.0
    p = [math.log(fit["crossover_rad_s"]), fit["delay_s"], fit["feedforward_gain"], psi]
    return model_columns(p, f, np.asarray(axes), _integrator(f), plant_response(plant_model(plant), f),
                         planar)  # fmt: skip


def plant_model(plant: dict):
    """A plant model from a trial's metadata ``plant`` mapping."""
    from pydantic import TypeAdapter

    from motorlab.tasks.tracking.protocol import Plant

    return TypeAdapter(Plant).validate_python(plant)
