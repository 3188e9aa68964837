"""A test fixture, not product code: a reaching results folder built from a simulated study.

The simulation writes a small study from a shortened copy of a shipped reaching protocol, in
this process (the ``motorlab simulate`` command's own process runs in
``tests/reaching/test_simulate_reaching.py`` and ``tests/reaching/conftest.py``; what is
checked here is the report); the tables are then written in the reaching analysis's output
format (the columns of ``trials.csv``, ``fits.csv``, ``curves.csv``, ``blocks.csv``,
``anova.csv``, ``pairwise.csv``, ``problems.csv``, the EM tables and ``analysis.json``) from
the learner's own truth (``truth.csv``: x before each trial plus Gaussian noise on channel
and clamp trials stands in for the measured adaptation) and
:func:`motorlab.analysis.statespace.fit_state_space`.  Nothing here is a reference value: the
report is tested for saying what these tables hold.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pandas as pd
from ruamel.yaml import YAML

from motorlab.analysis import pairwise_ttests, rm_anova
from motorlab.analysis.statespace import bootstrap_state_space

ROOT = Path(__file__).resolve().parents[1]
SPONTANEOUS = ROOT / "protocols" / "reaching-spontaneous-recovery.yaml"
NOISE_SD = 0.05
BLOCK = 8
PARAMS = (
    "a_fast",
    "b_fast",
    "a_slow",
    "b_slow",
    "a",
    "b",
    "tau_fast_trials",
    "tau_slow_trials",
    "tau_trials",
)


def short_protocol(folder: Path, trials: dict[str, int], *, drop: tuple[str, ...] = ()) -> Path:
    """The spontaneous-recovery protocol with phase -> trials, and the phases in ``drop`` removed."""
    yaml = YAML(typ="safe", pure=True)
    data = yaml.load(SPONTANEOUS.read_text())
    data["phases"] = [p for p in data["phases"] if p["name"] not in drop]
    for phase in data["phases"]:
        phase["trials"] = trials.get(phase["name"], phase["trials"])
        for catch in phase.get("catch", []):
            catch["probability"] = 0.25
    data["name"] = "reaching-report-test"
    path = folder / "protocol.yaml"
    with path.open("w") as fh:
        yaml.dump(data, fh)
    return path


def simulate(folder: Path, protocol: Path, participants: int = 3, seed: int = 4) -> Path:
    """``protocol`` simulated into ``folder/study`` by the function ``motorlab simulate``
    runs, in this process with one worker."""
    from motorlab.tasks.reaching.simulate import simulate_reaching_study

    study = folder / "study"
    simulate_reaching_study(protocol, study, participants=participants, seed=seed, jobs=1)
    return study


def _fit_row(pid, model, f, y, clamp, *, boot: int):
    boot_fit = bootstrap_state_space(f, y, clamp=clamp, n_boot=boot, seed=1, model=model)
    fit, ci = boot_fit.fit, boot_fit.ci
    values = boot_fit.estimates
    row = {"participant": pid, "model": model}
    for p in PARAMS:
        row[p] = values.get(p, np.nan)
        row[f"{p}_ci_low"], row[f"{p}_ci_high"] = ci.get(p, (np.nan, np.nan))
    row.update(aic=fit.aic, bic=fit.bic, n=fit.n, residual_sd=fit.residual_sd)
    return row, fit.curve


def _em_tables(curves) -> dict:
    """The EM tables of the reaching analysis for these curves (gain fixed at 1: the stand-in
    curves have no error measure)."""
    from motorlab.tasks.reaching.statespace_tables import (
        EMSettings,
        participant_statespace,
        study_statespace,
    )

    people = curves[curves["participant"] != "group"].assign(error=np.nan)
    settings = EMSettings(gain=None)
    parts = [participant_statespace(g, settings) for _, g in people.groupby("participant")]
    return study_statespace(parts, people, settings)[0]


def write_results(
    study: Path, out: Path, *, seed: int = 0, boot: int = 6, skip: tuple[str, ...] = ()
) -> Path:
    """Write the reaching analysis's tables for ``study`` into ``out`` (tables in ``skip`` not)."""
    rng = np.random.default_rng(seed)
    out.mkdir(parents=True, exist_ok=True)
    truth = pd.read_csv(study / "truth.csv", keep_default_na=False)
    truth["clamped"] = truth["clamped"].astype(str) == "True"
    trials, curves, fits, blocks = [], [], [], []
    measured_by = {}
    for pid, t in truth.groupby("participant"):
        t = t.sort_values("run")
        channel = t["rendered"].isin(["channel", "clamp"]).to_numpy()
        x = t["x"].to_numpy(float)
        y = np.where(channel, x + rng.normal(0, NOISE_SD, len(t)), np.nan)
        measured_by[pid] = y
        lateral = 0.012 * t["error"].to_numpy(float) + rng.normal(0, 0.0008, len(t))
        for r, yi, lat in zip(t.itertuples(), y, lateral, strict=True):
            trials.append(
                {
                    "participant": pid,
                    "run": r.run,
                    "phase": r.phase,
                    "phase_kind": r.phase_kind,
                    "index_in_phase": r.index_in_phase,
                    "direction_deg": r.direction_deg,
                    "rendered": r.rendered,
                    "catch": r.catch,
                    "perturbation": r.perturbation,
                    "clamped": r.clamped,
                    "peak_speed_m_s": 0.35,
                    "movement_time_s": 0.5,
                    "max_perpendicular_error_m": lat,
                    "initial_direction_error_deg": lat * 300,
                    "adaptation_index": yi,
                    "adaptation": yi,
                    "file": f"sub-{pid}/ses-reach/sub-{pid}_ses-reach_run-{r.run:04d}_reach.mcap",
                }
            )
    tr = pd.DataFrame(trials)
    first = truth[truth["participant"] == truth["participant"].iloc[0]].sort_values("run")
    f = first["perturbation"].to_numpy(float)
    clamp = first["clamped"].to_numpy(bool)
    stacked = np.array(list(measured_by.values()))
    counted = np.isfinite(stacked).sum(0)
    group = np.where(counted > 0, np.nansum(stacked, 0) / np.maximum(counted, 1), np.nan)
    for pid, y in [*measured_by.items(), ("group", group)]:
        row2, c2 = _fit_row(pid, "two-state", f, y, clamp, boot=boot)
        row1, c1 = _fit_row(pid, "one-state", f, y, clamp, boot=boot)
        fits += [row2, row1]
        for r, yi, a, b in zip(first.itertuples(), y, c2, c1, strict=True):
            curves.append(
                {
                    "participant": pid,
                    "run": r.run,
                    "phase": r.phase,
                    "perturbation": r.perturbation,
                    "clamped": r.clamped,
                    "measured": yi,
                    "fitted_two_state": a,
                    "fitted_one_state": b,
                }
            )
    field = tr[(tr["catch"] == "") & ~tr["clamped"]]
    for (pid, phase), g in field.groupby(["participant", "phase"], sort=False):
        g = g.sort_values("run")
        for k in range(0, len(g), BLOCK):
            part = g.iloc[k : k + BLOCK]
            blocks.append(
                {
                    "participant": pid,
                    "phase": phase,
                    "block": k // BLOCK + 1,
                    "n": len(part),
                    "lateral_error_m": part["max_perpendicular_error_m"].mean(),
                    "direction_error_deg": part["initial_direction_error_deg"].mean(),
                    "adaptation": np.nan,
                }
            )
    tables = {
        "trials": tr,
        "fits": pd.DataFrame(fits),
        "curves": pd.DataFrame(curves),
        "blocks": pd.DataFrame(blocks),
        "problems": pd.DataFrame(columns=["file", "problem"]),
    }
    tables.update(_em_tables(tables["curves"]))
    long = field.groupby(["participant", "phase"], as_index=False)[
        "max_perpendicular_error_m"
    ].mean()
    long = long.rename(columns={"max_perpendicular_error_m": "lateral_error_m"})
    a = rm_anova(long, dv="lateral_error_m", within="phase", subject="participant")
    a.insert(0, "metric", "lateral_error_m")
    a.insert(0, "seating", "")
    a["estimator"], a["method"], a["n_participants"] = "", "rm_anova", long.participant.nunique()
    tables["anova"] = a
    pw = pairwise_ttests(long, dv="lateral_error_m", within="phase", subject="participant")
    pw.insert(0, "metric", "lateral_error_m")
    tables["pairwise"] = pw
    for name, frame in tables.items():
        if name not in skip:
            frame.to_csv(out / f"{name}.csv", index=False)
    files = {
        str(p.relative_to(study)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(study.glob("sub-*/ses-reach/*.mcap"))
    }
    manifest = json.loads(next(study.glob("sub-*/ses-reach/session.json")).read_text())
    (out / "analysis.json").write_text(
        json.dumps(
            {
                "task": "reaching",
                "software_version": "test",
                "protocol": manifest["protocol"],
                "study": str(study),
                "participants": sorted(measured_by),
                "settings": {"bootstrap": boot, "block_trials": BLOCK},
                "files": files,
                "problems": 0,
            }
        )
    )
    return out
