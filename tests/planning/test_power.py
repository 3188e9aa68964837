"""Power analysis: the method's own checks (null rate, monotonic power, executors, seeding).

Monte-Carlo tolerances are 3 binomial standard deviations of the number of simulations used.
Designs are shrunk to 2 repetitions per level to keep the tests fast; the tests are about the
method, which does not depend on the repetition count.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from _protocols import TIMINGS, timed_protocol

from motorlab.errors import UsageError
from motorlab.planning.calibrate import calibrate_params
from motorlab.planning.power import (
    Effect,
    clopper_pearson,
    parse_effect,
    parse_participants,
    power_table,
    seating_design,
)
from motorlab.protocol import load_protocol

ROOT = Path(__file__).resolve().parents[2]
PROTOCOL_PATH = ROOT / "protocols" / "erdogan2014-resonance.yaml"
PROTOCOL = load_protocol(PROTOCOL_PATH)


def small(effect, metric="tau", reps=2, **kw):
    return replace(
        seating_design(PROTOCOL, "S1", effect=effect, metric=metric, **kw), n_repetitions=reps
    )


def test_null_rejection_rate_is_alpha():
    # 300 seatings: 3 binomial SDs are 0.038, so a doubled alpha (0.10) fails; at seed 7 the
    # rate is 0.050
    n = 300
    table = power_table(small("none"), [4], n_sims=n, seed=7, jobs=1)
    rate = float(table["power"].iloc[0])
    tol = 3 * math.sqrt(0.05 * 0.95 / n)  # 3 binomial SDs
    assert abs(rate - 0.05) < tol, rate
    assert table["failed"].iloc[0] == 0
    # Bonferroni keeps every pair at or below alpha / 10 per pair; together at most alpha.
    pairs = [c for c in table.columns if " vs " in c and not c.endswith(("ci_low", "ci_high"))]
    assert len(pairs) == 10
    assert float(table[pairs].to_numpy().mean()) < 0.005 + 3 * math.sqrt(0.005 / (10 * n))


def _rises(lo, hi, n):
    sd = math.sqrt(lo * (1 - lo) / n + hi * (1 - hi) / n)
    return hi - lo > 3 * sd


def test_power_rises_with_participants_and_effect():
    # 40 seatings a row: the rises (0.08 -> 0.55 with participants, 0.08 -> 0.55 with the
    # effect at seed 3) are 1.8 times the 3 SDs of the difference; equal powers never pass.
    n = 40
    strong = power_table(small("law:0.3"), [3, 8], n_sims=n, seed=3, jobs=1)
    weak = power_table(small("law:0.1"), [8], n_sims=n, seed=3, jobs=1)
    p3, p8 = strong["power"]
    assert _rises(p3, p8, n), (p3, p8)
    assert _rises(float(weak["power"].iloc[0]), p8, n)


def test_local_and_dask_executors_give_identical_tables():
    design = small("law:0.3")
    kw = dict(n_sims=12, seed=11)
    one = power_table(design, [3, 4], jobs=1, **kw)  # in this process: the reference
    pool = power_table(design, [3, 4], jobs=2, **kw)
    dask = power_table(design, [3, 4], executor="dask", jobs=2, dask_processes=False, **kw)
    pd.testing.assert_frame_equal(one, pool)
    pd.testing.assert_frame_equal(one, dask)
    other = power_table(design, [3, 4], n_sims=12, seed=12, jobs=1)
    assert not one.equals(other)


def test_columns_and_interval():
    table = power_table(small("none", metric="linf"), [3], n_sims=4, seed=0, jobs=1)
    assert list(table.columns[:5]) == [
        "participants",
        "power",
        "ci_low",
        "ci_high",
        "S1-G-lowest vs S1-G-lower",
    ]
    # Clopper-Pearson for 0/20 (scipy.stats.binomtest(0, 20).proportion_ci()): (0, 0.16843).
    low, high = clopper_pearson(0, 20)
    assert low == 0 and high == pytest.approx(0.168433, abs=1e-6)


def test_effects_set_the_model():
    means = small("means:S1-G-lowest=3.0,high_nominal=1.5")
    assert dict(means.params.tau_by_label) == {"S1-G-lowest": 3.0, "high_nominal": 1.5}
    none = small("none")
    assert none.params.tau_alpha == 0.0
    assert len({v for _, v in none.params.linf_hz_by_label}) == 1
    assert small("law:1.0").params.tau_alpha == 1.0
    with pytest.raises(UsageError, match="did you mean 'S1-G-lowest'"):
        small("means:S1-G-lowst=2")
    with pytest.raises(UsageError, match="law for tau"):
        small("law:0.5", metric="linf")
    for bad in ("law:x", "means:a", "means:a=-1", "bogus"):
        with pytest.raises(UsageError):
            parse_effect(bad)
    assert parse_effect(None) == Effect()


def test_parse_participants():
    assert parse_participants("5:8") == [5, 6, 7, 8]
    assert parse_participants("5:20:5") == [5, 10, 15, 20]
    assert parse_participants("7") == [7]
    assert parse_participants("10,5") == [5, 10]
    for bad in ("1", "8:5", "a", "5-8"):
        with pytest.raises(UsageError):
            parse_participants(bad)


def test_calibrate_recovers_known_spreads():
    # A two-way layout with known components: between sd 0.3, residual sd 0.2 (log tau).
    rng = np.random.default_rng(2)
    n, k = 400, 5
    subj = rng.normal(0, 0.3, (n, 1))
    resid = rng.normal(0, 0.2, (n, k))
    log_tau = np.log(2.0) + np.arange(k) * 0.1 + subj + resid
    fits = pd.DataFrame(
        {
            "participant": np.repeat(np.arange(n), k),
            "seating": "S1",
            "system": np.tile([f"s{j}" for j in range(k)], n),
            "estimator": "hilbert",
            "l0_hz": 1.0,
            "linf_hz": 1.4 * np.exp(0.5 * resid.ravel()),
            "tau_per_s": np.exp(log_tau.ravel()),
        }
    )
    params, summary = calibrate_params(fits, seating="S1", estimator="hilbert", n_repetitions=10)
    assert summary["tau_sd_between"] == pytest.approx(0.3, abs=0.03)
    assert summary["tau_sd_residual"] == pytest.approx(0.2, abs=0.01)
    assert params.tau_sd_system == pytest.approx(math.sqrt(0.2**2 - 0.3**2 / 10), abs=0.01)
    assert summary["linf_bias_sd_between"] < 0.02
    with pytest.raises(UsageError, match="missing"):
        calibrate_params(fits.drop(columns="tau_per_s"), n_repetitions=10)


@pytest.mark.parametrize("timing", TIMINGS[1:], ids=lambda p: f"catch{p[0]}of{p[1]}")
def test_other_catch_times_keep_alpha_and_have_power(timing, tmp_path):
    # With the catch at 5 s (12 s trials) or 15 s (25 s trials) the L0 window is the 2 s
    # before it: with no effect the rejection rate is alpha, and the default effect gives a
    # power that is neither 0 nor NaN (the fit used to keep L0 at 8-10 s: NaN at 15 s).
    protocol = load_protocol(timed_protocol(tmp_path, *timing))
    design = replace(seating_design(protocol, "S1", effect="none"), n_repetitions=2)
    assert design.settings.l0_window_s == (timing[0] - 2, timing[0])
    n = 200  # tolerance 0.046: the rates are 0.06 and 0.035; the defect's NaN fails any
    null = power_table(design, [4], n_sims=n, seed=7, jobs=1)
    rate = float(null["power"].iloc[0])
    assert abs(rate - 0.05) < 3 * math.sqrt(0.05 * 0.95 / n), rate  # 3 binomial SDs
    assert null["failed"].iloc[0] == 0
    model = replace(seating_design(protocol, "S1"), n_repetitions=2)
    table = power_table(model, [6], n_sims=20, seed=3, jobs=1)  # 0.95 at both catch times
    power = float(table["power"].iloc[0])
    assert table["failed"].iloc[0] == 0 and math.isfinite(power) and power > 0.2, power


def test_library_errors_name_parameters_and_the_cli_names_flags(capsys):
    from _cli import motorlab_here

    with pytest.raises(UsageError, match=r"^n_sims: "):
        power_table(small("none"), [3], n_sims=0)
    with pytest.raises(UsageError, match=r"^participants: "):
        parse_participants("1")
    # the command's main() in this process (both are refused before any simulation)
    code, _, err = motorlab_here("power", PROTOCOL_PATH, "--seating", "S1", "--sims", "0",
                                 capsys=capsys)  # fmt: skip
    assert code == 2 and err.startswith("error: --sims: expected"), err
    code, _, err = motorlab_here("power", PROTOCOL_PATH, "--seating", "S1", "--participants", "1",
                                 capsys=capsys)  # fmt: skip
    assert code == 2 and "error: --participants: " in err, err


@pytest.fixture
def small_chunks(monkeypatch):
    """Chunks of 512 trials instead of 4,096 (25 seatings of 2 participants, 6 of 8): the
    stopping rule and Ctrl-C act between chunks, so smaller ones check them on fewer
    seatings; the chunk size is chosen in this process and handed to the workers."""
    from motorlab.planning import power_simulation

    monkeypatch.setattr(power_simulation, "CHUNK_TRIALS", 512)


def test_precision_stops_each_row_at_its_interval_and_keeps_the_table_seeded(small_chunks):
    from motorlab.planning.power import half_width

    design = small("law:0.3")
    kw = dict(n_sims=100, precision=0.15, seed=5)
    table = power_table(design, [2, 8], jobs=1, **kw)
    # Each row ran until its 95 % half-width was at most 0.15, or to the 100 seatings; a row
    # near power 1 needs far fewer (all-rejecting n seatings: 0.025 ** (1/n) >= 0.7 -> 11).
    # At seed 5 the rows stop at 25 and 42 seatings (a chunk, and seven).
    for row in table.itertuples():
        assert row.half_width <= 0.15 or row.sims == 100, row
        assert row.half_width == pytest.approx(float(half_width(row.power * row.sims, row.sims)))
    assert table["sims"].min() < 100
    assert not table["partial"].any()
    # The stopping rule looks at chunks in their order: any worker count gives the same table.
    pd.testing.assert_frame_equal(table, power_table(design, [2, 8], jobs=2, **kw))
    # Without a precision every row runs all its seatings, as before early stopping.
    assert list(power_table(design, [2], n_sims=30, seed=5, jobs=1)["sims"]) == [30]


def test_ctrl_c_keeps_the_rows_finished_so_far_marked(small_chunks):
    from motorlab.planning.power import PowerInterrupted

    design = small("law:0.3")
    calls = []

    def progress(stage, done, total):
        calls.append((done, total))
        if total != calls[0][1]:  # Ctrl-C once the first look is in (a new estimate of the
            raise KeyboardInterrupt  # total): in the middle of the simulation

    with pytest.raises(PowerInterrupted) as caught:
        power_table(design, [2, 8], n_sims=2000, precision=0.02, seed=5, jobs=1,
                    progress=progress)  # fmt: skip
    table = caught.value.table
    assert len(table) >= 1
    assert isinstance(caught.value, KeyboardInterrupt)  # callers that only know Ctrl-C stop too
    for row in table.itertuples():
        finished = row.half_width <= 0.02 or row.sims == 2000
        assert row.partial == (not finished), row
    assert table["partial"].any()
    assert calls[0][0] == 0 and all(stage_total > 0 for _, stage_total in calls)
