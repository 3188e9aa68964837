"""The product on the machine's own numpy kernels: AVX-512 where the processor has it.

The suite switches numpy's AVX-512 kernels off (tests/conftest.py), because its golden numbers
and digests were written by the AVX2 ones and the two give other last bits of float64 sin, cos,
exp and log.  A researcher's machine runs what it has, so these tests run child processes
without that setting: on an AVX2 machine they check what the rest of the suite checks; on an
AVX-512 machine they check that

- the live verdict's numpy decimation is still scipy's ``resample_poly`` bit for bit (its
  Kaiser window was ``np.kaiser``, whose AVX-512 ``exp`` gave 2-12 taps of each filter other
  last bits than scipy's C-library one, so a live session's decimation differed from the batch
  analysis' in the last bits);
- the golden small study's numbers hold to :data:`NATIVE_RTOL` (the AVX-512 kernels moved its
  bootstrap bounds and p-values by up to 2.6e-12 relative on this project's machine).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from _kernels import native_env

from ._golden_study import GOLDEN, TABLES
from .test_golden_study import _differences

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
#: The golden study's numbers on other kernels: 2.6e-12 measured on an AVX-512 machine, 400
#: times that allowed for other processors' kernels.
NATIVE_RTOL = 1e-9

DECIMATION = """
import numpy as np
from scipy.signal import firwin, resample_poly
from motorlab.analysis import frequency as fr
bad = []
rng = np.random.default_rng(3)
for q in range(2, 41):
    fir = firwin(20 * q + 1, 1 / q, window=("kaiser", 5.0))
    if not np.array_equal(fr._antialias_fir(q).view(np.int64), fir.view(np.int64)):
        bad.append(("fir", q))
    for n in (2 * q + 1, 97, 1000, 5001):
        x = rng.normal(size=n)
        h, first = fr._padded_fir(q, n)
        got = fr._upfirdn_down(h, x, q, first, -(-n // q))
        want = resample_poly(x, 1, q, window=("kaiser", 5.0), padtype="line")
        if not np.array_equal(got.view(np.int64), want.view(np.int64)):
            bad.append(("decimate", q, n))
print(bad)
"""


def _native(*args: str) -> str:
    done = subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=ROOT,
                          env=native_env(), timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_the_live_decimation_is_resample_poly_bit_for_bit_on_the_machines_kernels():
    assert _native("-c", DECIMATION).strip() == "[]"


def test_the_golden_study_holds_on_the_machines_kernels():
    numbers = json.loads(_native(str(HERE / "_golden_study.py"), "--print"))
    golden = json.loads(GOLDEN.read_text())
    for table in TABLES:
        diffs = _differences(numbers[table], golden[table], rtol=NATIVE_RTOL)
        assert not diffs, "\n".join([table, *diffs[:10]])


#: The AVX-512 flags numpy's X86_V4 target needs (x86-64-v4).
X86_V4_FLAGS = {"avx512f", "avx512cd", "avx512bw", "avx512dq", "avx512vl"}


def _cpu_has_avx512() -> bool:
    """The processor's own word (Linux's /proc/cpuinfo), not numpy's."""
    try:
        return X86_V4_FLAGS <= set(Path("/proc/cpuinfo").read_text().split())
    except OSError:
        pytest.skip("no /proc/cpuinfo to tell whether the processor has AVX-512")


def test_the_switch_reaches_the_suites_own_processes_and_not_the_native_ones():
    """The suite's children run the AVX2 kernels (their golden bits need it); the native
    children run AVX-512 exactly where the processor has it (else the tests above would check
    nothing new); a numpy imported before the switch is refused, not silently left on AVX-512."""
    script = "import _kernels; print(_kernels.avx512_running())"
    tests = ROOT / "tests"

    def child(code: str, env=None) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              cwd=tests, env=env, timeout=120)  # fmt: skip

    assert child(script).stdout.strip() == "False"
    has = _cpu_has_avx512()
    assert child(script, native_env()).stdout.strip() == str(has)
    late = child("import numpy, _kernels; _kernels.switch_off_avx512()", native_env())
    if has:
        assert late.returncode != 0 and "before the suite could switch off" in late.stderr
    else:
        assert late.returncode == 0, late.stderr
