"""A live session's processes stay light: what they import.

The session process judges every learning and wash-out trial as it ends (decimation to 50 Hz,
the Hilbert tracker, the verdict).  scipy.signal, which once did that, costs about a second
of CPU to import, pandas, statsmodels and matplotlib more: none of them may be loaded by it.

The loop process (multiprocessing *spawn*) runs the loop only: it must not import the session's
main module again (``motorlab.cli.main`` and typer), nor the protocol models (pydantic) that
its arguments once carried.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SHORT = Path(__file__).resolve().parents[1] / "data" / "protocols" / "short.yaml"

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
import motorlab.tasks.resonance.live, motorlab.tasks.reaching.live, motorlab.tasks.reaching.validity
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


# A session's main module as the ``motorlab`` console script is (it imports the CLI's main), the
# loop process started from under ``if __name__ == "__main__"`` with the seating's protocol
# settings, then closed.
MAIN = f"""
from motorlab.cli.main import main  # as the console script does (typer and the CLI)
from motorlab.protocol import load_protocol
from motorlab.session.rtloop import LoopConfig, LoopProcess

if __name__ == "__main__":
    settings = load_protocol({str(SHORT)!r}).seating("A").settings
    loop = LoopProcess(LoopConfig(device="sim:adaptive", participant="P01", seed=0,
                                  rate_hz=settings.rates.haptic_hz, safety=settings.safety,
                                  y_constraint=settings.y_constraint, realtime_priority=False))
    print("READY=" + str(sorted(loop.info)))
    loop.close()
"""


def test_the_loop_process_imports_neither_the_sessions_main_module_nor_the_protocol(tmp_path):
    # -X importtime reaches the spawned child: each module's line appears once per process
    # that imports it.
    main = tmp_path / "session_main.py"
    main.write_text(MAIN)
    out = subprocess.run([sys.executable, "-X", "importtime", str(main)], capture_output=True,
                         text=True, check=True, cwd=tmp_path, timeout=120)  # fmt: skip
    assert "READY=" in out.stdout, out.stdout + out.stderr[-2000:]
    imported = [line.rsplit("|", 1)[-1].strip() for line in out.stderr.splitlines()
                if line.startswith("import time:")]  # fmt: skip
    assert "motorlab.session.paced" in imported  # the child's own imports are counted
    counts = {name: imported.count(name) for name in ("typer", "pydantic", "motorlab.protocol")}
    assert counts == {"typer": 1, "pydantic": 1, "motorlab.protocol": 1}, counts


def test_a_main_module_that_is_not_the_cli_still_reaches_the_child(monkeypatch, tmp_path):
    # A lab's own script may start a loop with trial classes of its own: spawn sends it.
    import multiprocessing.spawn
    import types

    from motorlab.cli import main as cli
    from motorlab.session.rtloop import _main_not_reimported

    script = types.ModuleType("__main__")
    script.__file__ = str(tmp_path / "lab_script.py")
    monkeypatch.setitem(sys.modules, "__main__", script)
    with _main_not_reimported():
        assert "init_main_from_path" in multiprocessing.spawn.get_preparation_data("loop")
    script.main = cli.main  # the console script: ``from motorlab.cli.main import main``
    with _main_not_reimported():
        data = multiprocessing.spawn.get_preparation_data("loop")
        assert "init_main_from_path" not in data and "init_main_from_name" not in data
    assert sys.modules["__main__"] is script
