"""A reduced `make paper` campaign through the same Makefile rules: every output file and table column."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from sinterflow.paths import PROJECT_DIR

pytestmark = [pytest.mark.engine, pytest.mark.slow]

REDUCED = ["PAPER_CAL=pa12_virgin", "PAPER_SIM=pa12_aged2", 'CAL_OPTS=--num-samples 8 --max-iterations 2']


def make(paper: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    result = subprocess.run(["make", "-C", str(PROJECT_DIR), f"PAPER={paper}", *REDUCED, *args],
                            capture_output=True, text=True, timeout=900)
    if check:
        assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


def columns(path: Path) -> list[str]:
    with open(path) as handle:
        lines = [ln for ln in handle if not ln.startswith("#")]
    return next(csv.reader(lines))


def test_reduced_campaign(tmp_path):
    paper = tmp_path / "paper"
    run = make(paper, "-j2", "paper")
    assert "[paper]" in run.stderr  # wall time per target
    for rel in ("cal/pa12_virgin-consistent/calibration.json", "cal/pa12_virgin-reference/calibration.json",
                "sim/pa12_aged2/summary.json", "sim/pa12_virgin-paper/summary.json", "frenkel/pa12_virgin.json",
                "predict/pa12_virgin-consistent/prediction.json", "predict/pa12_virgin-reference/prediction.json",
                "report.md", "timings.csv", "figures/pa12_virgin.png", "figures/pa12_ageing.png",
                "figures/fig17_stress_vs_rate.png", "figures/no_data_materials.png"):
        assert (paper / rel).is_file(), rel
    for stem in ("parameters", "times", "frenkel", "prediction"):
        assert (paper / "tables" / f"{stem}.csv").is_file() and (paper / "tables" / f"{stem}.md").is_file()
    expected_columns = {
        "parameters": ["config", "formulation", "radius_um", "separation_distance_um",
                       "separation_distance_cv_percent", "paper_separation_distance_um",
                       "separation_distance_diff_percent", "fluidity", "fluidity_cv_percent", "paper_fluidity",
                       "fluidity_diff_percent", "equivalent_viscosity_Pa_s", "rmse", "rmse_with_paper_parameters",
                       "iterations", "stopped_by", "converged", "noise_std", "paper_separation_distance_cv_percent",
                       "paper_fluidity_cv_percent", "material", "state"],
        "times": ["source", "formulation", "radius_um", "t_vis_s", "paper_t_vis_s", "t_vis_diff_percent",
                  "neck_ratio_at_t_vis", "paper_neck_ratio_at_t_vis", "t_neck_ratio_1_s", "paper_t_neck_ratio_1_s",
                  "t_neck_ratio_1_diff_percent", "t_full_merging_s", "paper_t_full_merging_s",
                  "t_full_merging_diff_percent", "time_resolution_s", "material", "state"],
        "frenkel": ["curve", "radius_um", "eta_original_ls_Pa_s", "rmse_original_ls", "eta_modified_ls_Pa_s",
                    "rmse_modified_ls", "eta_modified_rescaled_ls_Pa_s", "eta_original_maxov_Pa_s",
                    "eta_modified_maxov_Pa_s", "paper_viscosity_Pa_s", "eta_modified_ls_diff_percent",
                    "eta_modified_rescaled_ls_diff_percent", "consistent_equivalent_viscosity_Pa_s", "material",
                    "state"],
        "prediction": ["curve", "radius_um", "points", "rmse_consistent", "rmse_reference",
                       "inside_90_predictive_consistent", "inside_90_predictive_reference",
                       "inside_90_credible_consistent", "inside_90_credible_reference"],
    }
    for stem, expected in expected_columns.items():
        assert columns(paper / "tables" / f"{stem}.csv") == expected, stem
        units = (paper / "tables" / f"{stem}.csv").read_text().splitlines()[0]
        assert units.startswith("# units:"), stem
        with open(paper / "tables" / f"{stem}.csv") as handle:
            rows = list(csv.DictReader(line for line in handle if not line.startswith("#")))
        assert rows, stem
        md = (paper / "tables" / f"{stem}.md").read_text().splitlines()
        assert len([ln for ln in md if ln.startswith("| ")]) == len(rows) + 1, stem
    times = {r["source"]: r for r in csv.DictReader(
        ln for ln in open(paper / "tables" / "times.csv") if not ln.startswith("#"))}
    aged2 = times["paper's Table 4/5 values (pa12_aged2)"]
    assert float(aged2["paper_t_vis_s"]) == 1.9 and float(aged2["t_vis_s"]) > 0
    assert (paper / "figures" / "pa12_aged2.png").is_file()
    with open(paper / "tables" / "parameters.csv") as handle:
        rows = list(csv.DictReader(line for line in handle if not line.startswith("#")))
    reference = next(r for r in rows if r["formulation"] == "reference")
    assert float(reference["paper_fluidity"]) == 2.42  # Table 4, from data/materials.yaml
    prediction = json.loads((paper / "predict/pa12_virgin-consistent/prediction.json").read_text())
    assert len(prediction["curves"]) == 6 and all(c["rmse"] > 0 for c in prediction["curves"])
    assert all(0.0 <= c["inside_90_predictive"] <= 1.0 for c in prediction["curves"])
    report = (paper / "report.md").read_text()
    for text in ("PA12 virgin", "PA12 second aged", "Characteristic times", "Frenkel", "Predictive check",
                 "figures/fig17_stress_vs_rate.png", "rescaled modified Frenkel", "Pokluda",
                 "## Sintering stress (eq. 19)", "t = 0 row is an artefact", "conflicts with the paper's narrative"):
        assert text in report, text
    assert "printed rate" not in report and "corrected" not in report
    # the published modified Frenkel and its rescaled variant: same curves at 3/2 of the viscosity
    with open(paper / "tables" / "frenkel.csv") as handle:
        frenkel = list(csv.DictReader(line for line in handle if not line.startswith("#")))
    for row in frenkel:
        assert float(row["eta_modified_rescaled_ls_Pa_s"]) == pytest.approx(1.5 * float(row["eta_modified_ls_Pa_s"]),
                                                                            rel=1e-4)

    # nothing changed: nothing to do
    assert make(paper, "-q", str(paper / "report.md"), check=False).returncode == 0
    assert "sinterflow" not in make(paper, "-n", "paper").stdout
    # a changed config re-runs only what depends on it
    config = PROJECT_DIR / "configs" / "pa12_aged2.yaml"
    stamp = config.stat().st_mtime
    try:
        os.utime(config)
        planned = make(paper, "-n", "paper").stdout
    finally:
        os.utime(config, (stamp, stamp))
    assert "sim/pa12_aged2" in planned and "report" in planned
    assert "calibrate" not in planned and "fit-frenkel" not in planned and "predict" not in planned


def test_interrupted_campaign_resumes(tmp_path):
    """Removing a finished target's output re-runs that target only; a calibration resumes its iterations."""
    paper = tmp_path / "paper"
    shutil.rmtree(paper, ignore_errors=True)
    make(paper, "PAPER_FORMULATIONS=consistent", "paper")
    cal = paper / "cal" / "pa12_virgin-consistent"
    first = json.loads((cal / "calibration.json").read_text())
    (cal / "calibration.json").unlink()
    (cal / "iter_001" / "posterior.json").unlink()
    run = make(paper, "PAPER_FORMULATIONS=consistent", "paper")
    assert "calibrate" in run.stdout and "fit-frenkel" not in run.stdout
    again = json.loads((cal / "calibration.json").read_text())
    assert again["parameters"] == first["parameters"] and again["history"] == first["history"]
