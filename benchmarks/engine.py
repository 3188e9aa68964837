"""Engine figures: per-step cost, vectorised throughput, a naive baseline, and accuracy.

Run as ``python benchmarks/engine.py``; prints one JSON document.  Timings are medians of
repeated runs on this machine, measured in the same run as the baseline they are compared to.
"""

from __future__ import annotations

import json
import platform
import statistics
import sys
import time

import numpy as np

from motorlab.engine import Simulator, VirtualSystem, simulate
from motorlab.engine.simulate import step_coefficients

# Table 5.1 of the source (docs/task.md §2): a catch trial goes low nominal -> catch system.
LOW_NOMINAL = VirtualSystem(m=1.0, b=2.4, k=40.0, G=0.272, label="low nominal")
S1_HIGHEST = VirtualSystem(m=0.8, b=2.4, k=64.0, G=0.512, label="S1 highest")
HIGH_NOMINAL = VirtualSystem(m=0.8, b=2.4, k=64.0, G=0.32, label="high nominal")
REPEATS = 11


def hand(rate_hz: float, duration_s: float = 20.0):
    """A 0.2-5 Hz linear chirp of 5 cm and its derivative (m, m/s)."""
    t = np.arange(round(duration_s * rate_hz) + 1) / rate_hz
    phase = 2 * np.pi * (0.2 * t + 4.8 * t**2 / (2 * duration_s))
    return t, 0.05 * np.sin(phase), 0.05 * 2 * np.pi * (0.2 + 4.8 * t / duration_s) * np.cos(phase)


def median_time(fn, repeats: int = REPEATS) -> float:
    """Median wall time of ``repeats`` runs (s); the median shrugs off a busy neighbour."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def per_step_us(method: str, rate_hz: float) -> float:
    _, x1, v1 = hand(rate_hz)
    xs, vs = x1.tolist(), v1.tolist()  # a device hands the loop Python floats
    sim = Simulator(HIGH_NOMINAL, rate_hz, method=method)

    def run():
        sim.reset()
        step = sim.step
        for a, b in zip(xs, vs, strict=True):
            step(a, b)

    return median_time(run) / len(xs) * 1e6


def loop_overhead_us(rate_hz: float) -> float:
    """The bare Python loop and call around a step, for scale."""
    _, x1, v1 = hand(rate_hz)
    xs, vs = x1.tolist(), v1.tolist()

    def nothing(a, b):
        return a, b, a, b

    def run():
        for a, b in zip(xs, vs, strict=True):
            nothing(a, b)

    return median_time(run) / len(xs) * 1e6


def naive_numpy_us(rate_hz: float) -> float:
    """Baseline: the same recursion with 2x2 numpy matrices at every step."""
    _, x1, v1 = hand(rate_hz)
    s = HIGH_NOMINAL
    c = np.array(step_coefficients(s.m, s.b, s.k, s.G, 1.0 / rate_hz, "exact"))
    phi, prev, cur = c[:4].reshape(2, 2), c[4:8].reshape(2, 2), c[8:].reshape(2, 2)
    u = np.stack([x1, v1], axis=1)

    def run():
        z = np.zeros(2)
        for n in range(1, u.shape[0]):
            z = phi @ z + prev @ u[n - 1] + cur @ u[n]
            a2 = (s.G * (s.b * u[n, 1] + s.k * u[n, 0]) - s.b * z[1] - s.k * z[0]) / s.m
            -s.m * a2

    return median_time(run, repeats=3) / u.shape[0] * 1e6


def set_system_us() -> float:
    """Switching between two systems whose coefficients are cached."""
    sim = Simulator(LOW_NOMINAL, 500)
    sim.set_system(S1_HIGHEST)

    def run():
        for _ in range(5000):
            sim.set_system(S1_HIGHEST)
            sim.set_system(LOW_NOMINAL)

    return median_time(run) / 10000 * 1e6


def vectorised_samples_per_s(rate_hz: float, method: str) -> float:
    _, x1, v1 = hand(rate_hz)
    segments = [(0, LOW_NOMINAL), (x1.size // 2, S1_HIGHEST)]
    simulate(segments, x1, v1, rate_hz, method=method)  # warm-up (imports, coefficient cache)
    return x1.size / median_time(lambda: simulate(segments, x1, v1, rate_hz, method=method))


def accuracy() -> dict:
    """x2 against python-control's continuous forced_response, relative to the peak of x2."""
    import control

    out = {}
    for rate_hz in (500, 1000):
        t, x1, v1 = hand(rate_hz)
        ref = control.forced_response(HIGH_NOMINAL.position_tf(), T=t, U=x1).outputs
        for method in ("exact", "euler"):
            x2 = simulate([(0, HIGH_NOMINAL)], x1, v1, rate_hz, method=method).x2
            out[f"{method}_{rate_hz}hz"] = float(np.max(np.abs(x2 - ref)) / np.max(np.abs(ref)))
    return out


def main() -> None:
    figures: dict = {
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "machine": platform.machine(),
        "trial": "20 s 0.2-5 Hz chirp; vectorised runs switch low nominal -> S1 highest at 10 s",
    }
    step = {m: {f"{r}hz": per_step_us(m, r) for r in (500, 1000)} for m in ("exact", "euler")}
    naive = naive_numpy_us(500)
    figures["per_step_us"] = step
    figures["per_step_loop_overhead_us"] = loop_overhead_us(500)
    figures["set_system_cached_us"] = set_system_us()
    figures["baseline_numpy_per_step_us"] = naive
    figures["baseline_over_per_step"] = naive / step["exact"]["500hz"]
    vec = {
        m: {f"{r}hz": vectorised_samples_per_s(r, m) for r in (500, 1000)}
        for m in ("exact", "euler")
    }
    figures["vectorised_samples_per_s"] = vec
    # How many per-step samples one vectorised sample is worth, in time.
    figures["vectorised_over_per_step"] = vec["exact"]["500hz"] * step["exact"]["500hz"] * 1e-6
    figures["forced_response_rel_err"] = accuracy()
    print(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
