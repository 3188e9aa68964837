"""A small reaching study, its state-space fits and their pinned numbers.

Two parts, each with its own reference in ``tests/data/golden/reaching/small.json``, written by
the code *before* the reaching analysis was made faster (the commit that adds the file says
so); regenerate only for a deliberate change of results::

    python tests/analysis/_reaching_golden.py

- ``fits``: every bootstrap sample of the one- and two-state fits (gain fitted with the
  direction error, as the study's analysis does) of three participants' curves and of the
  group, from curves stored in the file.  It depends on nothing but the state-space code.
- ``study``: ``trials.csv``, ``fits.csv`` and ``curves.csv`` of the analysis of a study that
  ``simulate`` writes from a shortened copy of the shipped spontaneous-recovery protocol, with
  the SHA-256 of its trial files: when ``simulate`` writes other files, that part cannot speak
  for the analysis and says so.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _golden_study import _plain  # the resonance golden study's plain values

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "protocols" / "reaching-spontaneous-recovery.yaml"
GOLDEN = ROOT / "tests" / "data" / "golden" / "reaching" / "small.json"
PARTICIPANTS = 3
SEED = 11
BOOTSTRAP = 40
#: Trials per phase of the shortened protocol, and the share of channel trials.
TRIALS = {"baseline": 24, "adaptation": 72, "de-adaptation": 10, "error-clamp": 30}
CATCH_PROBABILITY = 0.25
#: The tables of the study part, and the columns of each that are pinned.
TABLES = {
    "trials": ("participant", "run", "phase", "rendered", "perturbation", "clamped",
               "peak_speed_m_s", "movement_time_s", "max_perpendicular_error_m",
               "initial_direction_error_deg", "adaptation_index", "adaptation"),
    "fits": None,  # every column
    "curves": ("participant", "run", "measured", "error", "fitted_two_state", "fitted_one_state"),
}  # fmt: skip
MODELS = ("one-state", "two-state")


def write_protocol(folder: Path) -> Path:
    from ruamel.yaml import YAML

    yaml = YAML(typ="safe", pure=True)
    data = yaml.load(SHIPPED.read_text())
    for phase in data["phases"]:
        phase["trials"] = TRIALS[phase["name"]]
        for catch in phase.get("catch", []):
            catch["probability"] = CATCH_PROBABILITY
    data["name"] = "reaching-golden"
    path = folder / "protocol.yaml"
    with path.open("w") as fh:
        yaml.dump(data, fh)
    return path


def build_study(folder: Path) -> Path:
    from motorlab.tasks.reaching.simulate import simulate_reaching_study

    study = folder / "study"
    simulate_reaching_study(
        write_protocol(folder), study, participants=PARTICIPANTS, seed=SEED, jobs=1
    )
    return study


def files_sha256(study: Path) -> str:
    """One digest of every trial file of the study, by path."""
    h = hashlib.sha256()
    for path in sorted(study.rglob("*.mcap")):
        h.update(path.relative_to(study).as_posix().encode())
        h.update(hashlib.sha256(path.read_bytes()).digest())
    return h.hexdigest()


def analyse(study: Path, *, jobs: int = 1):
    from motorlab.tasks.reaching.batch import ReachingOptions, analyze_reaching_study

    return analyze_reaching_study(study, options=ReachingOptions(bootstrap=BOOTSTRAP), jobs=jobs)


def table_numbers(frame, columns=None) -> dict:
    columns = list(frame.columns) if columns is None else list(columns)
    return {
        "columns": columns,
        "rows": [[_plain(v) for v in row] for row in frame[columns].itertuples(index=False)],
    }


def fit_inputs(curves) -> dict:
    """Each participant's fit inputs (the columns of ``curves.csv`` the fits read)."""
    out = {}
    for pid, sub in curves[curves["participant"] != "group"].groupby("participant", sort=True):
        sub = sub.sort_values("run")
        out[str(pid)] = {
            "perturbation": sub["perturbation"].astype(float).tolist(),
            "clamped": sub["clamped"].astype(bool).tolist(),
            "measured": [_plain(v) for v in sub["measured"].astype(float)],
            "error": [_plain(v) for v in sub["error"].astype(float)],
        }
    return out


def _array(values) -> np.ndarray:
    return np.array([math.nan if v is None else v for v in values], dtype=float)


def fit_samples(inputs: dict) -> dict:
    """Every bootstrap's samples and point fit: per participant and model, and the group's."""
    from motorlab.analysis.statespace import bootstrap_group_state_space, bootstrap_state_space

    out = {}
    people = sorted(inputs)
    for index, pid in enumerate(people):
        d = inputs[pid]
        for model in MODELS:
            boot = bootstrap_state_space(
                _array(d["perturbation"]), _array(d["measured"]),
                clamp=np.array(d["clamped"]), n_boot=BOOTSTRAP, seed=100 * index + len(model),
                model=model, gain="fit", error=_array(d["error"]),
            )  # fmt: skip
            out[f"{pid} {model}"] = _boot_numbers(boot)
    wide = {k: np.array([_array(inputs[p][k]) for p in people]) for k in ("perturbation",
            "measured", "error")}  # fmt: skip
    clamp = np.array([inputs[p]["clamped"] for p in people])
    for model in MODELS:
        boot = bootstrap_group_state_space(
            wide["perturbation"], wide["measured"], clamp=clamp, n_boot=BOOTSTRAP,
            seed=7 + len(model), model=model, gain="fit", error=wide["error"],
        )  # fmt: skip
        out[f"group {model}"] = _boot_numbers(boot)
    return out


def _boot_numbers(boot) -> dict:
    fit = boot.fit
    return {
        "names": list(boot.names),
        "samples": boot.samples.tolist(),
        "estimates": [boot.estimates[k] for k in boot.names],
        "curve": fit.curve.tolist(),
        "rss": fit.rss,
        "residual_sd": fit.residual_sd,
        "aic": fit.aic,
        "bic": fit.bic,
    }


def golden_numbers(folder: Path) -> dict:
    study = build_study(folder)
    res = analyse(study)
    inputs = fit_inputs(res.curves)
    return {
        "study": {
            "files_sha256": files_sha256(study),
            **{name: table_numbers(getattr(res, name), cols) for name, cols in TABLES.items()},
        },
        "fit_inputs": inputs,
        "fits": fit_samples(inputs),
    }


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory(prefix="motorlab-reaching-golden-") as tmp:
        numbers = golden_numbers(Path(tmp))
    GOLDEN.parent.mkdir(parents=True, exist_ok=True)
    GOLDEN.write_text(json.dumps(numbers, indent=None, separators=(",", ":")) + "\n")
    print(f"wrote {GOLDEN} ({GOLDEN.stat().st_size} bytes)", file=sys.stderr)
