"""numpy's AVX-512 kernels, switched off for the suite and every process it starts.

numpy picks its float64 sin, cos, exp and log kernels by the processor: AVX2 or AVX-512. The two
give other last bits, and the suite's golden numbers and digests were written by the AVX2 ones:
on an AVX-512 machine 26 of them failed by a last bit (a bootstrap bound of the golden study by
2.6e-12 relative).  The product itself runs what the machine has;
tests/analysis/test_native_kernels.py checks it there, in processes without this setting.
"""

from __future__ import annotations

import os
import sys

#: numpy's AVX-512 dispatch targets: numpy 2.4's names, then 1.26's (unknown ones are ignored).
AVX512_TARGETS = ("X86_V4", "AVX512_ICL", "AVX512_SPR", "AVX512F", "AVX512CD", "AVX512_SKX",
                  "AVX512_CLX", "AVX512_CNL")  # fmt: skip
VARIABLE = "NPY_DISABLE_CPU_FEATURES"


def switch_off_avx512() -> None:
    """Add :data:`AVX512_TARGETS` to ``NPY_DISABLE_CPU_FEATURES`` for this process (numpy not
    yet imported) and its children; a numpy already running them is a usage error."""
    disabled = os.environ.get(VARIABLE, "").replace(",", " ").split()
    os.environ[VARIABLE] = " ".join(dict.fromkeys([*disabled, *AVX512_TARGETS]))
    if "numpy" in sys.modules and avx512_running():
        import pytest

        raise pytest.UsageError(
            "tests/conftest.py: numpy was imported (by a plugin?) before the suite could switch "
            f"off its AVX-512 kernels; run with {VARIABLE}='{' '.join(AVX512_TARGETS)}'"
        )


def avx512_running() -> bool:
    """Whether this process's numpy runs AVX-512 kernels."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:  # numpy 1.26
        from numpy.core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    return any(__cpu_features__.get(t) for t in __cpu_dispatch__ if t in AVX512_TARGETS)


def native_env() -> dict:
    """This process's environment without the switch (a variable the user set is kept)."""
    env = dict(os.environ)
    kept = [f for f in env.pop(VARIABLE, "").split() if f not in AVX512_TARGETS]
    if kept:
        env[VARIABLE] = " ".join(kept)
    return env
