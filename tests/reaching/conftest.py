"""The reaching tests' shared study: one short spontaneous-recovery study, simulated and
analysed by the real commands once per test process, read by the analysis's tests and the
simulate -> analyze -> report chain (tests that change it work on a copy)."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import pytest


class CommandStudy(NamedTuple):
    """A study and its results folder, and the ``motorlab`` runs that wrote them."""

    lengths: list[int]
    study: Path
    out: Path
    simulate_stderr: str
    analyze_stderr: str


@pytest.fixture(scope="session")
def recovery_study(tmp_path_factory) -> CommandStudy:
    """A short spontaneous-recovery study of 3 participants, simulated and analysed by the
    commands (``-j 2``, 4 resamples: the tests read the point estimates, and the intervals
    only for being there)."""
    from _cli import motorlab
    from _reaching import SHIPPED_REACHING, shortened

    folder = tmp_path_factory.mktemp("sr")
    # baseline 16, exposure 96, counter-exposure 10, error clamp 32: long enough an exposure
    # for the slow state to carry the recovery.
    lengths = [16, 96, 10, 32]
    shipped = {p.stem: p for p in SHIPPED_REACHING}["reaching-spontaneous-recovery"]
    proto = shortened(shipped, folder, lengths)
    study, out = folder / "study", folder / "out"
    simulated = motorlab("simulate", proto, "-n", 3, "-o", study, "-j", "2")
    assert simulated.returncode == 0, simulated.stderr
    analysed = motorlab("analyze", study, "--out", out, "--bootstrap", 4, "-j", "2")
    assert analysed.returncode == 0, analysed.stderr
    assert "analysed 462 reaching trials of 3 participants" in analysed.stdout
    return CommandStudy(lengths, study, out, simulated.stderr, analysed.stderr)
