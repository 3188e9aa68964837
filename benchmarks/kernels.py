"""The compiled state-space loops against their own Python functions, and what compiling costs.

For each kernel of :mod:`motorlab.analysis._compiled` (the recursion without and with its
sensitivities, the two-state and one-state Kalman filters and smoothers), on one schedule of
``--trials`` trials (740: a participant of the shipped spontaneous-recovery protocol), the
median time of one call compiled and of the same call run by the interpreter (``py_func``),
measured in the same run, alternating, ``--repeats`` times; and, in fresh processes, the cost of
the first call: importing numba and loading the kernels from numba's cache (``warm``), and the
same with the cache emptied (compiling).  Prints JSON.

    python benchmarks/kernels.py [--trials 740] [--repeats 7]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from motorlab.analysis import _compiled
from motorlab.analysis import statespace_kalman as kalman
from motorlab.analysis import statespace_model as model

_FIRST_CALL = (
    "import time; t = time.perf_counter(); from motorlab.analysis import _compiled; "
    "_compiled.warm(); print(time.perf_counter() - t)"
)


def _inputs(n: int):
    rng = np.random.default_rng(0)
    u = np.where(np.arange(n) < n // 8, 0.0, 1.0)
    w = (rng.random(n) > 0.35).astype(float)
    ymask = w == 0.0
    y = np.where(ymask, rng.normal(0.5, 0.1, n), 0.0)
    zmask = ~ymask
    z = np.where(zmask, rng.normal(0.2, 0.05, n), 0.0)
    return u, w, ymask, y, zmask, z, np.where(zmask, u, 0.0)


def _calls(n: int) -> dict:
    inputs = _inputs(n)
    u, w = inputs[0], inputs[1]
    rates = (0.92, 0.03, 0.996, 0.004)
    noise = (1e-4, 0.9, 0.01, -0.35, 4e-4, 0.35, 0.01)
    out, jac = np.empty(n), np.empty((n, 4))
    _, pred2, filt2 = kalman._filter_two_kernel.py_func(*rates, *noise, *inputs)
    _, pred1, filt1 = kalman._filter_one_kernel.py_func(*rates[2:], *noise, *inputs)
    return {
        "states": (model._states_kernel, (u, w, *rates, 0.0, 0.0, out)),
        "states_with_sensitivities": (
            model._sensitivities_kernel,
            (u, w, *rates, 0.0, 0.0, out, jac),
        ),
        "filter_two_state": (kalman._filter_two_kernel, (*rates, *noise, *inputs)),
        "smoother_two_state": (kalman._smooth_two_kernel, (*rates, w, pred2, filt2)),
        "filter_one_state": (kalman._filter_one_kernel, (*rates[2:], *noise, *inputs)),
        "smoother_one_state": (kalman._smooth_one_kernel, (*rates[2:], w, pred1, filt1)),
    }


def _time(fn, args, loops: int) -> float:
    t = time.perf_counter()
    for _ in range(loops):
        fn(*args)
    return (time.perf_counter() - t) / loops


def _first_call(cache: str | None) -> float:
    env = dict(os.environ)
    if cache is not None:
        env["NUMBA_CACHE_DIR"] = cache
    done = subprocess.run([sys.executable, "-c", _FIRST_CALL], capture_output=True, text=True,
                          env=env, check=True, timeout=600)  # fmt: skip
    return float(done.stdout.strip())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=740)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    if not _compiled.enabled():
        sys.exit("numba is not importable (or MOTORLAB_COMPILE=0): nothing to compare")
    _compiled.warm()
    calls = _calls(args.trials)
    kernels = {}
    for name, (kernel, call_args) in calls.items():
        compiled_s, python_s = [], []
        for _ in range(args.repeats):
            compiled_s.append(_time(kernel, call_args, 200))
            python_s.append(_time(kernel.py_func, call_args, 3))
        c, p = statistics.median(compiled_s), statistics.median(python_s)
        kernels[name] = {"compiled_us": round(c * 1e6, 2), "python_us": round(p * 1e6, 1),
                         "speedup": round(p / c, 1)}  # fmt: skip
    loads, compiles = [], []
    for _ in range(3):
        loads.append(_first_call(None))
        empty = tempfile.mkdtemp(prefix="numba-cache-")
        try:
            compiles.append(_first_call(empty))
        finally:
            shutil.rmtree(empty, ignore_errors=True)
    print(json.dumps({
        "trials": args.trials,
        "repeats": args.repeats,
        "kernels": kernels,
        "first_call_cached_s": {"median": round(statistics.median(loads), 3),
                                "all": [round(v, 3) for v in loads]},
        "first_call_compiling_s": {"median": round(statistics.median(compiles), 3),
                                   "all": [round(v, 3) for v in compiles]},
    }, indent=1))  # fmt: skip


if __name__ == "__main__":
    main()
