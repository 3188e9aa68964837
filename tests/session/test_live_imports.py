"""A live session's process stays light: what it imports to judge a trial.

The session process judges every learning and wash-out trial as it ends (decimation to 50 Hz,
the Hilbert tracker, the verdict).  scipy.signal, which once did that, costs about a second
of CPU to import, pandas, statsmodels and matplotlib more: none of them may be loaded by it.
"""

from __future__ import annotations

import subprocess
import sys

HEAVY = ("scipy.signal", "scipy.stats", "scipy.interpolate", "pandas", "statsmodels",
         "matplotlib")  # fmt: skip

# The session process' modules for both tasks and the device adapters, then the judgement of
# a 2.5 s learning trial at 1 kHz (a hand oscillating at 0.9 Hz) as the session machine makes
# it, and the same for a wash-out trial at 500 Hz.
CODE = f"""
import sys
import numpy as np
import motorlab.cli.main, motorlab.cli.run
import motorlab.session.live, motorlab.session.runner, motorlab.session.rtloop
import motorlab.tasks.resonance.live, motorlab.tasks.reaching.live
import motorlab.devices.registry, motorlab.devices.udp
from motorlab.analysis import learning_verdict
from motorlab.session import machine

answers = []
for rate in (1000.0, 500.0):
    t = np.arange(int(2.5 * rate)) / rate
    x1 = 0.03 * np.sin(2 * np.pi * 0.9 * t) + 1e-4 * np.cos(2 * np.pi * 7.0 * t)
    f = machine.excitation_frequency(x1, rate)
    answers.append((round(f, 2), learning_verdict(f, 0.9, tolerance=0.05)))
print("ANSWERS=" + repr(answers))
print("HEAVY=" + ",".join(m for m in {HEAVY!r} if m in sys.modules))
"""


def test_judging_a_trial_in_the_session_process_imports_no_scipy_signal_pandas_or_statsmodels(
    tmp_path,
):
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True,
                         check=True, cwd=tmp_path)  # fmt: skip
    lines = out.stdout.strip().splitlines()
    assert lines[-2] == "ANSWERS=[(0.9, 'within'), (0.9, 'within')]", out.stdout + out.stderr
    assert lines[-1] == "HEAVY=", out.stdout + out.stderr
