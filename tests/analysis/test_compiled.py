"""The compiled loops (motorlab.analysis._compiled) against their own Python functions.

Each kernel is compiled by numba from its Python function, ``py_func``; the two must give the
same floats to the last bit (numba without fast-math keeps IEEE order: no reassociation, no
fused multiply-add) and raise the same errors.  The reference is the Python function itself,
run by the interpreter; tests/reaching/test_analysis_speed.py checks the wrappers against the
code before the kernels (plain Python loops), and the golden studies check whole analyses.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

from motorlab.analysis import _compiled
from motorlab.analysis import statespace_kalman as kalman
from motorlab.analysis import statespace_model as model


def _schedule(rng, n, *, measured=0.4, group=False):
    u = np.where(rng.random(n) < 0.25, 0.0, rng.choice([-1.0, 0.5, 1.0], n))
    w = rng.random(n) if group else (rng.random(n) > 0.2).astype(float)
    ymask = rng.random(n) < measured
    zmask = rng.random(n) < 0.5
    y = np.where(ymask, rng.normal(0.4, 0.2, n), 0.0)
    z = np.where(zmask, rng.normal(0.1, 0.05, n), 0.0)
    fe = np.where(zmask, u, 0.0)
    return u, w, ymask, y, zmask, z, fe


CASES = [(n, seed, group) for n, seed in ((0, 1), (1, 2), (2, 3), (57, 4), (740, 5))
         for group in (False, True)]  # fmt: skip
RATES = [(0.92, 0.03, 0.996, 0.004), (0.5, 0.5, 0.999, 1e-6), (0.0, 0.0, 0.99, 0.03)]


def _same(a, b):
    """Equal to the last bit, NaNs in the same places, arrays of the same shape."""
    if isinstance(a, tuple):
        assert isinstance(b, tuple) and len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _same(x, y)
        return
    if isinstance(a, np.ndarray):
        assert a.shape == b.shape and a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
        return
    assert a == b or (np.isnan(a) and np.isnan(b)), (a, b)


@pytest.fixture(scope="module", autouse=True)
def compiled_kernels():
    _compiled.warm()
    kernels = [model._states_kernel, model._sensitivities_kernel, kalman._filter_two_kernel,
               kalman._smooth_two_kernel, kalman._filter_one_kernel, kalman._smooth_one_kernel]  # fmt: skip
    assert all(k.is_compiled for k in kernels), "numba is a dependency: the kernels must compile"


@pytest.mark.parametrize("n, seed, group", CASES)
@pytest.mark.parametrize("rates", RATES)
def test_the_recursion_kernels_are_their_python_functions(n, seed, group, rates):
    u, w, *_ = _schedule(np.random.default_rng(seed), n, group=group)
    for x0 in ((0.0, 0.0), (0.1, -0.3)):
        got = np.empty(n), np.empty(n)
        model._states_kernel(u, w, *rates, *x0, got[0])
        model._states_kernel.py_func(u, w, *rates, *x0, got[1])
        _same(got[0], got[1])
        jac = np.empty((n, 4)), np.empty((n, 4))
        model._sensitivities_kernel(u, w, *rates, *x0, got[0], jac[0])
        model._sensitivities_kernel.py_func(u, w, *rates, *x0, got[1], jac[1])
        _same(got[0], got[1])
        _same(jac[0], jac[1])


def test_a_batch_of_recursions_is_each_recursion_alone():
    rng = np.random.default_rng(7)
    u = np.stack([_schedule(rng, 90)[0] for _ in range(5)])
    w = (rng.random((5, 90)) > 0.3).astype(float)
    p = np.column_stack([rng.uniform(0.5, 0.9, 5), rng.uniform(0.1, 0.3, 5),
                         rng.uniform(0.95, 0.999, 5), rng.uniform(0.001, 0.05, 5)])  # fmt: skip
    x0 = rng.normal(0.0, 0.1, (5, 2))
    for sens in (False, True):
        x, jac = model.run_states_batch(u, w, p, x0, sens)
        for r in range(5):
            xr, jr = model.run_states(u[r], w[r], tuple(p[r]), tuple(x0[r]), sens)
            _same(x[r], xr)
            if sens:
                _same(jac[r], jr)


NOISE = [
    (1e-4, 0.9, 0.01, -0.35, 4e-4, 0.35, 0.01),  # q, g, r, c_z, r_z, scale, offset
    (0.0, 1.1, 0.02, -0.3, 1e-3, 0.3, -0.02),  # no state noise
    (1e-300, 1e-8, 1e-300, 2.0, 1e-300, -2.0, 5.0),  # variances at the floor
]


@pytest.mark.parametrize("n, seed, group", [c for c in CASES if c[0] > 0])
@pytest.mark.parametrize("noise", range(len(NOISE)))
def test_the_filter_and_smoother_kernels_are_their_python_functions(n, seed, group, noise):
    inputs = _schedule(np.random.default_rng(seed), n, group=group)
    w = inputs[1]
    for rates in RATES:
        two = kalman._filter_two_kernel(*rates, *NOISE[noise], *inputs)
        _same(two, kalman._filter_two_kernel.py_func(*rates, *NOISE[noise], *inputs))
        _, pred, filt = two
        _same(kalman._smooth_two_kernel(*rates, w, pred, filt),
              kalman._smooth_two_kernel.py_func(*rates, w, pred, filt))  # fmt: skip
        one = kalman._filter_one_kernel(*rates[2:], *NOISE[noise], *inputs)
        _same(one, kalman._filter_one_kernel.py_func(*rates[2:], *NOISE[noise], *inputs))
        _, pred, filt = one
        _same(kalman._smooth_one_kernel(*rates[2:], w, pred, filt),
              kalman._smooth_one_kernel.py_func(*rates[2:], w, pred, filt))  # fmt: skip


@pytest.mark.parametrize("kernel, rates", [(kalman._filter_two_kernel, RATES[0]),
                                           (kalman._filter_one_kernel, RATES[0][2:])])  # fmt: skip
def test_a_non_positive_innovation_variance_raises_as_python_s_log_does(kernel, rates):
    # r = -1 with a zero prior variance makes the first innovation's variance -1: math.log's
    # ValueError in Python, which the compiled loop must raise too (numba's log gives NaN).
    inputs = _schedule(np.random.default_rng(3), 20, measured=1.0)
    noise = (1e-4, 1.0, -1.0, -0.35, 4e-4, 0.35, 0.01)
    for call in (kernel, kernel.py_func):
        with pytest.raises(ValueError, match="math domain error"):
            call(*rates, *noise, *inputs)
    # A NaN variance is no error in either (math.log(nan) is nan): the likelihood is NaN.
    nan_noise = (1e-4, 1.0, float("nan"), -0.35, 4e-4, 0.35, 0.01)
    assert np.isnan(kernel(*rates, *nan_noise, *inputs)[0])
    assert np.isnan(kernel.py_func(*rates, *nan_noise, *inputs)[0])


def test_without_numba_s_compilation_the_python_functions_run():
    # MOTORLAB_COMPILE=0 (or numba missing): the same numbers from the interpreter.
    code = (
        "import numpy as np\n"
        "from motorlab.analysis import _compiled\n"
        "from motorlab.analysis.statespace_model import run_states, _states_kernel\n"
        "x, _ = run_states(np.ones(5), np.ones(5), (0.9, 0.1, 0.99, 0.01), (0.0, 0.0), False)\n"
        "assert not _states_kernel.is_compiled and not _compiled.enabled()\n"
        "import sys; assert 'numba' not in sys.modules\n"
        "print(repr(x.tolist()))\n"
    )
    env = {**os.environ, "MOTORLAB_COMPILE": "0"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=120, check=True)  # fmt: skip
    x, _ = model.run_states(np.ones(5), np.ones(5), (0.9, 0.1, 0.99, 0.01), (0.0, 0.0), False)
    assert out.stdout.strip() == repr(x.tolist())


def _from_source(source: str):
    """A function defined from text: numba finds no file to cache its machine code beside."""
    namespace: dict = {}
    exec(source, namespace)  # the tests' own constant source
    return namespace["f"]


def test_a_loop_with_nowhere_to_cache_is_compiled_in_memory():
    # numba's cache=True refuses a function it cannot cache (here: no file; for an installed
    # package, no writable folder): the kernel is then compiled without a cache.
    kernel = _compiled.Kernel(_from_source("def f(x):\n    return x * 2.0 + 1.0\n"), None)
    with _no_warning():
        assert kernel(3.0) == 7.0
    assert kernel.is_compiled


def test_a_loop_numba_cannot_compile_warns_once_and_runs_as_python():
    # Code numba's version does not take (an object() here): one warning, then Python.
    source = "def f(x):\n    marker = object()\n    return x * 2.0 if marker else 0.0\n"
    kernel = _compiled.Kernel(_from_source(source), None)
    with pytest.warns(RuntimeWarning, match="numba could not compile f .*the same numbers"):
        assert kernel(3.0) == 6.0
    with _no_warning():
        assert kernel(4.0) == 8.0
    assert not kernel.is_compiled


@contextlib.contextmanager
def _no_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def test_a_session_s_modules_do_not_load_numba():
    # Compiled on the first call, never on import: the analysis modules load without numba.
    code = (
        "import sys\n"
        "import motorlab.analysis.statespace_em, motorlab.analysis.statespace_kalman\n"
        "import motorlab.cli.main\n"
        "assert 'numba' not in sys.modules, 'numba imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
