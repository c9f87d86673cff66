"""End-to-end command line: `sinterflow simulate`, `batch` and `engine info` on the built engine."""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import pytest

from sinterflow.paths import CONFIGS_DIR

pytestmark = pytest.mark.engine

VIRGIN = CONFIGS_DIR / "pa12_virgin.yaml"
COLUMNS = ["time_s", "a_over_R", "regime", "plastic_overlap_m", "normal_force_N", "sintering_stress_Pa"]
UNITS = {"time_s": "s", "a_over_R": "1", "regime": "1", "plastic_overlap_m": "m", "normal_force_N": "N",
         "sintering_stress_Pa": "Pa"}
SUMMARY_KEYS = {"t_vis_s", "t_neck_ratio_1_s", "final_neck_ratio", "parameters", "engine_hash", "engine_steps",
                "wall_time_s"}


def read_curve(path: Path) -> tuple[list[str], list[str], list[dict[str, str]]]:
    """(comment lines, header columns, rows as text) of a curve.csv."""
    lines = path.read_text().splitlines()
    comments = [ln for ln in lines if ln.startswith("#")]
    body = [ln for ln in lines if not ln.startswith("#")]
    rows = list(csv.DictReader(body))
    return comments, body[0].split(","), rows


def test_batch_api_is_bitwise_the_single_runs(engine):
    """The batch API: pairs sharing one launch give exactly (float equality) the curves of lone runs."""
    import numpy as np

    from sinterflow.config import load_config
    from sinterflow.simulate import simulate_many

    cfg = load_config(VIRGIN)
    params = [cfg.pair(fluidity=f, separation_distance=d) for f, d in ((2.7e-5, 6.5e-7), (1e-5, 3e-7), (8e-5, 1.5e-6))]
    together = simulate_many(params, t_end=3.0, output_interval=cfg.output_interval, engine=engine)
    assert len({c.info["run_dir"] for c in together}) == 1
    assert {c.info["pairs_in_launch"] for c in together} == {3}
    for p, curve in zip(params, together):
        alone = simulate_many([p], t_end=3.0, output_interval=cfg.output_interval, engine=engine)[0]
        assert alone.info["pairs_in_launch"] == 1
        assert np.array_equal(curve.time_s, alone.time_s)
        assert np.array_equal(curve.neck_ratio, alone.neck_ratio)
        assert np.array_equal(curve.plastic_overlap, alone.plastic_overlap)
        assert np.array_equal(curve.regime, alone.regime)
    assert not np.array_equal(together[0].neck_ratio, together[1].neck_ratio)


def simulated_time(summary: dict, steps: int) -> float:
    """The time [s] of engine step `steps` under summary.json's time steps (tc/50, then the later step)."""
    ts = summary["time_steps"]
    if ts["late_from_output"] is None:
        return steps * ts["timestep_s"]
    boundary = ts["late_from_output"] * ts["steps_per_output"]
    return min(steps, boundary) * ts["timestep_s"] + max(0, steps - boundary) * ts["late_timestep_s"]


def simulate(run_cli, out: Path, *args, config: Path = VIRGIN, env: dict | None = None) -> dict:
    result = run_cli("simulate", config, "--output", out, *args, env=env)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    return json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def virgin_run(tmp_path_factory, engine):
    """One `sinterflow simulate configs/pa12_virgin.yaml` for the checks below."""
    import subprocess
    import sys

    out = tmp_path_factory.mktemp("virgin") / "out"
    script = Path(sys.executable).parent / "sinterflow"
    result = subprocess.run([str(script), "simulate", str(VIRGIN), "--output", str(out)], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return out, result, json.loads((out / "summary.json").read_text())


def test_simulate_leaves_all_files(virgin_run):
    out, result, _ = virgin_run
    for name in ("curve.csv", "summary.json", "curve.png", "in.pairs", "log.liggghts"):
        assert (out / name).is_file(), name
        assert (out / name).stat().st_size > 0, name
    assert "pair_style      gran model sintering" in (out / "in.pairs").read_text()
    assert "LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0" in (out / "log.liggghts").read_text()
    assert "final a/R = 1.269" in result.stdout
    assert "at rest from 6.167 s, where the engine stopped" in result.stdout


def test_simulate_no_plot_writes_the_same_curve_without_a_figure(virgin_run, run_cli, tmp_path):
    out, _, summary = virgin_run
    result = run_cli("simulate", VIRGIN, "--output", tmp_path / "np", "--no-plot")
    assert result.returncode == 0, result.stderr
    assert not (tmp_path / "np" / "curve.png").exists()
    assert json.loads((tmp_path / "np" / "summary.json").read_text())["files"]["plot"] is None
    assert (tmp_path / "np" / "curve.csv").read_text() == (out / "curve.csv").read_text()


def test_curve_csv_columns_units_and_rows(virgin_run):
    out, _, summary = virgin_run
    comments, header, rows = read_curve(out / "curve.csv")
    assert header[:len(COLUMNS)] == COLUMNS
    units = next(ln for ln in comments if ln.startswith("# units:"))
    for name, unit in UNITS.items():
        assert f"{name} [{unit}]" in units
    expected_rows = round(summary["t_end_s"] / summary["output_interval_s"]) + 1
    assert expected_rows == 121
    assert len(rows) == expected_rows
    times = [float(r["time_s"]) for r in rows]
    for k, t in enumerate(times):
        assert t == pytest.approx(k / 6, rel=1e-9, abs=1e-12)  # csv keeps 10 significant digits
    ratio = [float(r["a_over_R"]) for r in rows]
    assert all(b >= a - 1e-9 for a, b in zip(ratio, ratio[1:])), "a/R must not decrease"
    plateau = math.sqrt(summary["derived"]["fluid_limit_overlap_m"] / summary["parameters"]["radius"])
    assert plateau == pytest.approx(1.269, abs=1e-3)
    assert ratio[-1] == pytest.approx(plateau, rel=1e-4)
    assert summary["final_neck_ratio"] == pytest.approx(ratio[-1], rel=1e-9)
    assert {int(r["regime"]) for r in rows} == {1, 2, 3}
    regimes = [int(r["regime"]) for r in rows]
    assert regimes == sorted(regimes), "the regime never goes back"


def test_summary_keys_and_consistency(virgin_run):
    out, _, summary = virgin_run
    assert SUMMARY_KEYS <= set(summary)
    _, _, rows = read_curve(out / "curve.csv")
    times = [float(r["time_s"]) for r in rows]
    assert times[0] < summary["t_vis_s"] < times[-1]
    assert times[0] < summary["t_neck_ratio_1_s"] < times[-1]
    # a/R = 1 is crossed between the two outputs around t_neck_ratio_1_s
    k = next(i for i, r in enumerate(rows) if float(r["a_over_R"]) >= 1.0)
    assert times[k - 1] <= summary["t_neck_ratio_1_s"] <= times[k]
    first_viscous = next(i for i, r in enumerate(rows) if int(r["regime"]) == 3)
    assert summary["t_vis_first_output_s"] == pytest.approx(times[first_viscous], abs=1e-9)
    # the 2 -> 3 switch lies between the last visco-elastic output and the first viscous one
    assert times[first_viscous - 1] <= summary["t_vis_s"] <= times[first_viscous]
    assert float(rows[first_viscous - 1]["a_over_R"]) <= summary["neck_ratio_at_t_vis"]
    assert summary["neck_ratio_at_t_vis"] <= float(rows[first_viscous]["a_over_R"])
    params = summary["parameters"]
    from sinterflow.config import load_config

    shipped = load_config(VIRGIN)
    assert params["radius"] == shipped.radius == 32.1e-6
    assert params["fluidity"] == shipped.fluidity
    assert params["separation_distance"] == shipped.separation_distance
    assert params["formulation"] == "consistent"
    # the engine stops at the output from which the pair is at rest (fully merged); summary.json says so
    at_rest = summary["unchanging"]["from_s"]
    assert summary["t_full_merging_s"] < at_rest <= summary["t_full_merging_s"] + 2 * summary["output_interval_s"]
    # the stiff bound's collision time (k2max = 10 k1, e = 0.1: tc / 3.852), and the late step below its fifth
    derived = summary["derived"]
    assert derived["stiff_collision_time_s"] == pytest.approx(derived["collision_time_s"] / 3.852, rel=1e-3)
    ts = summary["time_steps"]
    assert ts["late_timestep_s"] <= 0.2 * derived["stiff_collision_time_s"]
    assert ts["timestep_s"] == summary["timestep_s"] and ts["late_timestep_s"] > 2 * ts["timestep_s"]
    assert ts["steps_per_output"] % ts["late_steps_per_output"] == 0   # the dump frequency can change at the switch
    assert simulated_time(summary, summary["engine_steps"]) == pytest.approx(at_rest, rel=1e-12)
    assert ts["late_from_output"] * summary["output_interval_s"] < at_rest
    deck = (out / "in.pairs").read_text()
    runs = [int(ln.split()[1]) for ln in deck.splitlines() if ln.startswith("run") and "pre no" in ln]
    # one run per output in each loop; the late loop stands first in the deck (its outputs re-read least)
    assert runs == [ts["late_steps_per_output"], ts["steps_per_output"]]
    outputs = round(summary["t_end_s"] / summary["output_interval_s"])
    early = ts["late_from_output"]
    assert f"segment loop {early}" in " ".join(deck.split())
    assert f"late_segment loop {outputs - early}" in " ".join(deck.split())
    steps_set = [float(ln.split()[1]) for ln in deck.splitlines() if ln.startswith("timestep")]
    assert steps_set == [ts["timestep_s"], ts["late_timestep_s"]]
    assert (summary["engine_steps"] - early * runs[0]) % runs[1] == 0
    assert f"pair 1 {summary['engine_steps']}" in (out / "log.liggghts").read_text()
    assert "at rest from t =" in (out / "curve.csv").read_text()
    assert summary["wall_time_s"] > 0
    from sinterflow.engine.profile import find_engine

    assert summary["engine_hash"] == find_engine().hash
    assert summary["config"]["file"] == str(VIRGIN)


def test_curve_png(virgin_run):
    out, _, _ = virgin_run
    data = (out / "curve.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 10_000


def analytic_times(summary: dict) -> tuple[float, float]:
    """(t at a/R = 1, t_vis) [s] of the three-stage law (eqs. 7, 8, 16) for a summary's parameters."""
    from sinterflow.physics import analytic

    p = summary["parameters"]
    t1 = analytic.three_stage_time_to(1.0, p["radius"], p["compliance"], p["surface_tension"], p["fluidity"],
                                      p["separation_distance"])
    t_vis, _ = analytic.viscous_transition(p["radius"], p["fluidity"], p["separation_distance"], p["surface_tension"])
    return t1, t_vis


# The consistent formulation follows the analytic law within 0.06 % (README); t(a/R = 1) is interpolated
# linearly between outputs (measured 2e-5 to 4e-5 off), t_vis is located between outputs from the stage-2
# power law (measured 0.08 % to 0.17 % off).
T1_REL, TVIS_REL = 2e-4, 3e-3


def test_shipped_config_follows_the_analytic_times(virgin_run):
    _, _, base = virgin_run
    t1, t_vis = analytic_times(base)
    assert base["t_neck_ratio_1_s"] == pytest.approx(t1, rel=T1_REL)
    assert base["t_vis_s"] == pytest.approx(t_vis, rel=TVIS_REL)


def test_radius_override_slows_growth(run_cli, tmp_path, virgin_run):
    _, _, base = virgin_run
    summary = simulate(run_cli, tmp_path / "r40", "--radius", "40e-6")
    assert summary["parameters"]["radius"] == 40e-6
    t1, t_vis = analytic_times(summary)
    assert summary["t_neck_ratio_1_s"] == pytest.approx(t1, rel=T1_REL)
    assert summary["t_vis_s"] == pytest.approx(t_vis, rel=TVIS_REL)
    # in stage 3, t(a/R = 1) = R / (8 C1 γ): proportional to R
    assert summary["t_neck_ratio_1_s"] / base["t_neck_ratio_1_s"] == pytest.approx(40 / 32.1, rel=2 * T1_REL)
    # the plateau a/R depends on the ratio delta_f / R only
    assert summary["final_neck_ratio"] == pytest.approx(base["final_neck_ratio"], rel=1e-5)


def test_fluidity_and_separation_overrides_are_recorded(run_cli, tmp_path, virgin_run):
    _, _, base = virgin_run
    summary = simulate(run_cli, tmp_path / "fs", "--fluidity", "5.4e-5", "--separation-distance", "1.3e-6",
                       "--t-end", "5")
    assert summary["parameters"]["fluidity"] == 5.4e-5
    assert summary["parameters"]["separation_distance"] == 1.3e-6
    assert summary["parameters"]["radius"] == 32.1e-6
    t1, t_vis = analytic_times(summary)
    assert summary["t_neck_ratio_1_s"] == pytest.approx(t1, rel=T1_REL)
    assert summary["t_vis_s"] == pytest.approx(t_vis, rel=TVIS_REL)


def test_formulation_override(run_cli, tmp_path):
    summary = simulate(run_cli, tmp_path / "ref", "--formulation", "reference", "--t-end", "2")
    assert summary["parameters"]["formulation"] == "reference"
    # the paper's Table 4 values for virgin PA12 (reference formulation), as the config says
    assert summary["parameters"]["fluidity"] == pytest.approx(2.42)
    assert summary["parameters"]["separation_distance"] == pytest.approx(2.8e-7)
    _, _, rows = read_curve(tmp_path / "ref" / "curve.csv")
    assert (tmp_path / "ref" / "curve.csv").read_text().count("formulation: reference") == 1
    assert len(rows) == 13


def test_t_end_override(run_cli, tmp_path):
    summary = simulate(run_cli, tmp_path / "t2", "--t-end", "2")
    _, _, rows = read_curve(tmp_path / "t2" / "curve.csv")
    assert len(rows) == 13
    assert [float(r["time_s"]) for r in rows] == pytest.approx([k / 6 for k in range(13)], rel=1e-9, abs=1e-12)
    assert summary["t_end_s"] == 2.0
    assert summary["final_neck_ratio"] < 1.0
    assert summary["t_neck_ratio_1_s"] is None


def test_engine_option_and_variable_are_used_by_simulate(run_cli, tmp_path, engine):
    summary = simulate(run_cli, tmp_path / "opt", "--t-end", "1", "--engine", engine.path)
    assert summary["engine"]["origin"] == "--engine"
    assert summary["engine"]["path"] == engine.path
    env = {**os.environ, "SINTERFLOW_LIGGGHTS": engine.path}
    summary_env = simulate(run_cli, tmp_path / "env", "--t-end", "1", env=env)
    assert summary_env["engine"]["origin"] == "SINTERFLOW_LIGGGHTS"
    # the same binary gives the same curve as the cached engine
    cached = simulate(run_cli, tmp_path / "cache", "--t-end", "1")
    assert cached["engine"]["origin"] == "cache"
    assert (tmp_path / "env" / "curve.csv").read_text() == (tmp_path / "cache" / "curve.csv").read_text()


def test_engine_info_json(run_cli, engine):
    result = run_cli("engine", "info", "--json", env={k: v for k, v in os.environ.items()
                                                      if k != "SINTERFLOW_LIGGGHTS"})
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert {"path", "hash", "liggghts_version", "models"} <= set(info)
    assert info["path"] == engine.path and Path(info["path"]).is_file()
    assert info["hash"] == engine.hash and len(info["hash"]) == 16
    assert info["liggghts_version"] == "3.8.0"
    assert "sintering" in info["models"]
    assert info["origin"] == "cache"
    plain = run_cli("engine", "info")
    assert f"path: {engine.path}" in plain.stdout


def test_engine_info_with_variable_and_option(run_cli, engine, tmp_path):
    env = {**os.environ, "SINTERFLOW_LIGGGHTS": engine.path}
    by_env = json.loads(run_cli("engine", "info", "--json", env=env, cwd=tmp_path).stdout)
    assert list(tmp_path.iterdir()) == [], "probing the engine must not leave files (log.liggghts) in the cwd"
    assert by_env["origin"] == "SINTERFLOW_LIGGGHTS"
    assert by_env["path"] == engine.path
    assert by_env["liggghts_version"] == engine.liggghts_version == "3.8.0"
    assert "sintering" in by_env["models"]
    by_option = json.loads(run_cli("engine", "info", "--json", "--engine", engine.path).stdout)
    assert by_option["origin"] == "--engine"
    assert by_option["liggghts_version"] == "3.8.0"
    assert "sintering" in by_option["models"]
    assert by_option["hash"] == by_env["hash"]
    # --engine wins over the variable
    both = json.loads(run_cli("engine", "info", "--json", "--engine", engine.path, env=env).stdout)
    assert both["origin"] == "--engine"


def test_batch_matches_single_runs(run_cli, tmp_path):
    table = tmp_path / "table.csv"
    sets = [("2.7e-5", "6.5e-7"), ("1.0e-5", "3.0e-7"), ("8.0e-5", "1.5e-6")]
    table.write_text("fluidity,separation_distance\n" + "".join(f"{f},{d}\n" for f, d in sets))
    result = run_cli("batch", VIRGIN, table, "--output", tmp_path / "batch", "--t-end", "5")
    assert result.returncode == 0, result.stderr
    assert "3 parameter sets in 1 engine launch" in result.stdout
    batch = json.loads((tmp_path / "batch" / "batch.json").read_text())
    assert batch["engine_launches"] == 1
    assert [s["fluidity"] for s in batch["sets"]] == [float(f) for f, _ in sets]
    lines = (tmp_path / "batch" / "curves.csv").read_text().splitlines()
    rows = list(csv.DictReader(ln for ln in lines if not ln.startswith("#")))
    assert {r["set"] for r in rows} == {"0", "1", "2"}
    for k, (fluidity, separation) in enumerate(sets):
        out = tmp_path / f"single{k}"
        simulate(run_cli, out, "--fluidity", fluidity, "--separation-distance", separation, "--t-end", "5")
        _, _, single = read_curve(out / "curve.csv")
        mine = [r for r in rows if r["set"] == str(k)]
        assert len(mine) == len(single) == 31
        assert [r["time_s"] for r in mine] == [r["time_s"] for r in single]
        assert [r["a_over_R"] for r in mine] == [r["a_over_R"] for r in single]
        assert [r["regime"] for r in mine] == [r["regime"] for r in single]
    # the sets differ, so the comparison above is not trivially true
    finals = {r["a_over_R"] for r in rows if float(r["time_s"]) == 5.0}
    assert len(finals) == 3


def test_t_end_not_a_multiple_of_the_output_interval(run_cli, tmp_path):
    """The requested 1.09 s is recorded and covered: the curve runs to the first output at or after it (7/6 s)."""
    summary = simulate(run_cli, tmp_path / "t109", "--t-end", "1.09")
    _, _, rows = read_curve(tmp_path / "t109" / "curve.csv")
    times = [float(r["time_s"]) for r in rows]
    assert summary["t_end_requested_s"] == 1.09
    assert times[-2] < 1.09 <= times[-1]
    assert times[-1] == pytest.approx(7 / 6, rel=1e-9)
    assert summary["t_end_s"] == pytest.approx(7 / 6, rel=1e-12)
    assert simulated_time(summary, summary["engine_steps"]) == pytest.approx(7 / 6, rel=1e-12)


# ----------------------------------------------------------------------------- a user's own material

MY_MATERIAL = """materials:
  MyPA:
    name: a user's polyamide
    surface_tension: {value: 0.080, unit: N/m, source: my datasheet 2025}
    compliance: {value: 2.58e-10, unit: 1/Pa, source: paper Table 2 (PA12 row)}
"""


def _user_config(tmp_path: Path, material: str, extra: str = "") -> Path:
    text = VIRGIN.read_text().replace("material: PA12", material, 1).replace("t_end: 20.0", "t_end: 2.0") + extra
    path = tmp_path / "mine.yaml"
    path.write_text(text)
    return path


def test_user_material_by_file_option_and_inline_block(run_cli, tmp_path):
    """γ doubled (80 mN/m) halves the stage-3 time scale: t(a/R = 1) = R/(8 C1 γ); all three ways give one curve."""
    (tmp_path / "my_materials.yaml").write_text(MY_MATERIAL)
    in_config = _user_config(tmp_path, "material: MyPA\nmaterials: my_materials.yaml")
    by_config = simulate(run_cli, tmp_path / "a", config=in_config)
    assert by_config["parameters"]["surface_tension"] == 0.080
    plain = _user_config(tmp_path, "material: MyPA")
    plain = plain.rename(tmp_path / "plain.yaml")
    by_option = simulate(run_cli, tmp_path / "b", "--materials", tmp_path / "my_materials.yaml", config=plain)
    inline = _user_config(tmp_path, "material:\n  name: MyPA\n"
                                    "  surface_tension: {value: 0.080, unit: N/m, source: my datasheet 2025}\n"
                                    "  compliance: {value: 2.58e-10, unit: 1/Pa, source: paper Table 2}")
    by_inline = simulate(run_cli, tmp_path / "c", config=inline)
    curves = {k: (tmp_path / k / "curve.csv").read_text().split("time_s,", 1)[1] for k in "abc"}
    assert curves["a"] == curves["b"] == curves["c"]
    shipped = simulate(run_cli, tmp_path / "d", "--t-end", "2")
    t1_mine, _ = analytic_times({**by_inline, "parameters": {**by_inline["parameters"]}})
    assert by_option["t_neck_ratio_1_s"] == pytest.approx(t1_mine, rel=T1_REL)
    assert shipped["t_neck_ratio_1_s"] is None  # PA12's γ: a/R = 1 only at 3.7 s


def test_fit_frenkel_takes_the_material_from_the_data_header(run_cli, tmp_path):
    """A PS file is fitted with PS's γ (35.6 mN/m) and compared with PS's viscosity (93 Pa s)."""
    from sinterflow.paths import DATA_DIR

    ps = DATA_DIR / "neck_growth" / "raw" / "PS_virgin_R30.00um_Hejmady_Rseries.csv"
    out = tmp_path / "fit.json"
    result = run_cli("fit-frenkel", ps, "--output", out)
    assert result.returncode == 0, result.stderr
    fit = json.loads(out.read_text())
    assert fit["material"] == "PS"
    assert fit["paper_viscosity_Pa_s"] == 93.0
    assert fit["curves"][0]["surface_tension_N_per_m"] == 0.0356
    assert "93 Pa s" in result.stdout
    names = {f["name"] for f in fit["curves"][0]["fits"].values()}
    assert names == {"Frenkel", "modified Frenkel", "rescaled modified Frenkel (x3/2)"}
    fits = fit["curves"][0]["fits"]
    # same curves at 3/2 of the viscosity
    assert fits["modified_rescaled"]["viscosity"] == pytest.approx(1.5 * fits["modified"]["viscosity"], rel=1e-6)
    assert fits["modified_rescaled"]["rmse"] == pytest.approx(fits["modified"]["rmse"], rel=1e-6)
    # a shipped curve can be named from anywhere
    named = run_cli("fit-frenkel", ps.name, "--output", tmp_path / "named.json", cwd=tmp_path)
    assert named.returncode == 0, named.stderr
    assert json.loads((tmp_path / "named.json").read_text())["curves"][0]["fits"] == fit["curves"][0]["fits"]
    # an explicit --material wins over the header
    forced = run_cli("fit-frenkel", ps, "--material", "PA12", "--output", tmp_path / "pa12.json")
    assert forced.returncode == 0, forced.stderr
    assert json.loads((tmp_path / "pa12.json").read_text())["curves"][0]["surface_tension_N_per_m"] == 0.040
