"""`sinterflow bed` on the real engine: deposition, packing, force scale, shrinkage, determinism, ranks, resume,
and bad input refused before the engine starts."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from sinterflow.bed.pipeline import run_bed
from sinterflow.bed.plan import make_plan
from sinterflow.config import load_config
from sinterflow.decks import bed as deck
from sinterflow.errors import ConfigError

PARAMETERS = {"consistent": {"separation_distance": 5.96e-7, "fluidity": 2.72e-5}}   # as pa12_virgin.yaml
RADIUS = 32.1e-6


def write_config(path: Path, *, bed: dict, t_end: float = 1.0, output_interval: float = 0.25,
                 parameters: dict = PARAMETERS) -> Path:
    """A PA12 bed config with the given bed section (monodisperse R = 32.1 µm unless bed gives sizes)."""
    section = {"sizes": {"kind": "monodisperse", "radius": RADIUS}, "particles": 100, "box_diameters": [5, 5],
               "seed": 3, **bed}
    path.write_text(yaml.safe_dump({"material": "PA12", "formulation": "consistent", "parameters": parameters,
                                    "t_end": t_end, "output_interval": output_interval, "bed": section}))
    return path


def read_bed_csv(path: Path) -> tuple[list[str], np.ndarray]:
    lines = [ln for ln in Path(path).read_text().splitlines() if not ln.startswith("#")]
    return lines[0].split(","), np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])


def column(path: Path, name: str) -> np.ndarray:
    header, rows = read_bed_csv(path)
    return rows[:, header.index(name)]


def run(config: Path, output: Path, engine, *, ranks: int = 1, lateral: str = "periodic", **kw) -> dict:
    cfg = load_config(config)
    plan = make_plan(cfg, lateral=lateral)
    output.mkdir(parents=True, exist_ok=True)
    return run_bed(plan, output, engine, cfg_raw=cfg.raw, ranks=ranks, plot=False, echo=None, **kw)


# ----------------------------------------------------------------------------- bad input: no engine, no output


BAD = [
    ({"box": [40e-6, 1e-3], "box_diameters": None}, "bed.box", "smaller than the largest"),
    ({"height": 2e-4}, "bed.height", "more particles than fit"),
    ({"renderer": "povray"}, "renderer", "must be one of"),
    ({"sizes": {"kind": "monodisperse", "radius": -3e-5}}, "radius", "outside"),
    ({"sizes": {"kind": "monodisperse", "radius": 0.0}}, "radius", "outside"),
    ({"timestep_fraction": 0.0}, "bed.timestep_fraction", "outside"),
    ({"timestep_fraction": float("inf")}, "bed.timestep_fraction", "finite"),
    ({"timestep_fraction": 1e-300}, "bed.timestep_fraction", "engine steps"),
    ({"realisations": 0}, "bed.realisations", "at least 1"),
    ({"realisations": 1.5}, "bed.realisations", "integer"),
]


@pytest.mark.parametrize("bed, field, words", BAD)
def test_bad_bed_input_is_refused_before_the_engine_starts(tmp_path, run_cli, bed, field, words):
    section = {k: v for k, v in bed.items() if v is not None}
    config = write_config(tmp_path / "bad.yaml", bed=section)
    if bed.get("box_diameters", 1) is None:
        data = yaml.safe_load(config.read_text())
        del data["bed"]["box_diameters"]
        config.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    result = run_cli("bed", str(config), "--output", str(out))
    assert result.returncode == 2, result.stderr
    text = result.stderr.strip()
    assert "Traceback" not in text and len(text.splitlines()) == 1, text
    assert str(config) in text and field in text and words in text and "Fix:" in text, text
    assert not out.exists()


def test_a_size_distribution_that_does_not_reach_one_is_refused(tmp_path, run_cli):
    csv = tmp_path / "psd.csv"
    csv.write_text("diameter_m,cumulative_volume_fraction\n3e-5,0.0\n6e-5,0.5\n9e-5,0.9\n")
    config = write_config(tmp_path / "bad.yaml", bed={"sizes": {"kind": "measured", "file": "psd.csv"}})
    result = run_cli("bed", str(config), "--output", str(tmp_path / "out"))
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    assert str(csv) in result.stderr and "Fix:" in result.stderr
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------------- engine runs


@pytest.mark.engine
def test_an_unstable_sintering_stage_is_an_error_not_a_curve(tmp_path, run_cli):
    """At tc/10 the 100-particle layer flies apart in the first output interval (measured: 46 of 100 particles
    left, silently, before the decks asked LIGGGHTS to stop on lost atoms): an error with the fix, no bed.csv.
    The unloading branch is made softer (k2max = 2 k1), so that the stiff bound on every step (tc2/5, tc/8
    here; tc/19.3 at the shipped k2max = 10 k1, where tc/10 now runs at tc/19.3) leaves tc/10 as asked."""
    config = write_config(tmp_path / "unstable.yaml", bed={"timestep_fraction": 0.1})
    data = yaml.safe_load(config.read_text())
    config.write_text(yaml.safe_dump({**data, "contact": {"unloading_ratio": 2.0}}))
    out = tmp_path / "out"
    result = run_cli("bed", str(config), "--output", str(out), timeout=600)
    assert result.returncode != 0, result.stdout
    assert "Traceback" not in result.stderr, result.stderr
    assert "Lost atoms" in result.stderr and "bed.timestep_fraction" in result.stderr, result.stderr
    assert (out / deck.SETTLED_DATA).is_file()                  # the deposition is kept
    assert not (out / "bed.csv").exists() and not (out / "summary.json").exists()


@pytest.fixture(scope="session")
def mpi_engine():
    """The cached MPI engine; fails (not skips) when `sinterflow engine build --mpi` has not been run."""
    from sinterflow.engine.profile import find_engine

    return find_engine(mpi=True)


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory):
    """100 monodisperse PA12 particles, deposited and sintered for 1 s on 1 rank (the shared reference)."""
    from sinterflow.engine.profile import find_engine

    base = tmp_path_factory.mktemp("bed")
    config = write_config(base / "bed.yaml", bed={})
    summary = run(config, base / "a", find_engine())
    return base, config, summary


@pytest.mark.engine
def test_settled_monodisperse_layer_is_a_random_packing_with_small_overlaps(reference_run):
    base, _, summary = reference_run
    phi = summary["settled_packing_fraction"]
    assert 0.55 <= phi <= 0.64, phi
    overlaps = summary["settled_overlaps"]
    assert overlaps["max_particle_overlap_over_R"] <= 0.01 and overlaps["max_plate_overlap_over_R"] <= 0.01
    assert summary["deposition"]["settled_kinetic_energy_J"] < summary["deposition"]["threshold_J"]
    header, rows = read_bed_csv(base / "a" / "bed.csv")
    assert header[:4] == ["time_s", "packing_fraction", "layer_height_m", "linear_shrinkage"]
    assert np.all(np.diff(rows[:, header.index("packing_fraction")]) > 0)      # it densifies
    assert (base / "a" / "contacts" / "contacts_0004.csv.gz").is_file()
    assert (base / "a" / "restart" / f"bed.{summary['steps_per_output'] * 4}.restart").is_file()


@pytest.mark.engine
def test_same_seed_gives_the_same_layer_bit_for_bit(reference_run, engine):
    base, config, _ = reference_run
    run(config, base / "b", engine)
    assert (base / "a" / "bed.csv").read_bytes() == (base / "b" / "bed.csv").read_bytes()
    assert (base / "a" / deck.SETTLED_DATA).read_bytes() == (base / "b" / deck.SETTLED_DATA).read_bytes()


@pytest.mark.engine
def test_gravity_enters_the_sintering_stage_in_the_model_force_units(reference_run, engine, tmp_path):
    """Gravity on and off: the densification rate differs by about the physical ratio of gravity to sintering
    stress (rho g h against gamma/R: ~1e-3 for this 0.25 mm layer), not by orders of magnitude.

    One trajectory each, from the same settled layer, at tc/50: there the two runs stay on one trajectory (measured
    0.07 % in shrinkage, 0.02 % in packing-fraction gain).  At tc/100 and tc/200 gravity's 3e-4 share of the contact
    forces flips an early rearrangement, and the difference (2.3 %, 1.6 %) is the spread between realisations of
    a chaotic layer, which says nothing about gravity (README, "Powder beds", time step)."""
    base, config, summary = reference_run
    runs = {}
    for name, gravity in (("on", True), ("off", False)):
        data = yaml.safe_load(config.read_text())
        data["bed"].update({"sintering_gravity": gravity, "timestep_fraction": 0.02})
        path = tmp_path / f"{name}.yaml"
        path.write_text(yaml.safe_dump(data))
        runs[name] = _sinter_settled(path, base / "a" / deck.SETTLED_DATA, tmp_path / name, engine)
    for name, tolerance in (("linear_shrinkage", 0.01), ("packing_fraction", 0.01)):
        on = column(runs["on"] / "bed.csv", name)
        off = column(runs["off"] / "bed.csv", name)
        on_rate, off_rate = on[-1] - on[0], off[-1] - off[0]
        assert on_rate > 0.02
        assert abs(on_rate - off_rate) / on_rate <= tolerance, (name, on_rate, off_rate)
    # the force scale: g s with s = Fa / (pi gamma D)
    s = summary["force_scale"]["s"]
    assert 5e-7 < s < 5e-6 and summary["force_scale"]["sintering_gravity_m_s2"] == pytest.approx(9.81 * s)


def _sinter_settled(config: Path, settled: Path, out: Path, engine, *, ranks: int = 1, seed: int = 0) -> Path:
    """Sinter realisation `seed` of a settled layer with the config's plan into out (no deposition)."""
    from sinterflow.bed.ensemble import write_perturbed
    from sinterflow.bed.pipeline import write_results
    from sinterflow.bed.run import _sinter_layout, sinter

    plan = make_plan(load_config(config))
    out.mkdir(parents=True)
    write_perturbed(settled, out / deck.SETTLED_DATA, _sinter_layout(plan), plan.reference.density, seed)
    info = {"ranks": ranks, "sintering": sinter(plan, out, engine, ranks=ranks, timeout_s=600, resume_step=None,
                                                echo=None)}
    write_results(plan, out, info, plot=False)
    return out


@pytest.mark.engine
def test_one_and_two_ranks_give_the_same_densification(reference_run, mpi_engine, tmp_path):
    """The sintering stage of the same settled layer on 2 MPI ranks: the densification curves within 1 % of the
    1-rank run's. (A deposition on 2 ranks is another, statistically equivalent layer: measured settled packing
    fraction 0.5973 against 0.5997, and a 100-particle layer's shrinkage varies by ~10 % between layers.)"""
    import shutil

    from sinterflow.bed.pipeline import write_results
    from sinterflow.bed.run import sinter

    base, config, _ = reference_run
    out = tmp_path / "two"
    out.mkdir()
    shutil.copy(base / "a" / deck.SETTLED_DATA, out / deck.SETTLED_DATA)
    plan = make_plan(load_config(config))
    info = {"ranks": 2, "sintering": sinter(plan, out, mpi_engine, ranks=2, timeout_s=600, resume_step=None,
                                            echo=None)}
    write_results(plan, out, info, plot=False)
    log = (out / "sinter" / "segment_01" / "log.liggghts").read_text()
    assert "2 by 1 by 1 MPI processor grid" in log or "1 by 2 by 1 MPI processor grid" in log
    for name in ("packing_fraction", "linear_shrinkage", "neck_ratio_mean"):
        one = column(base / "a" / "bed.csv", name)
        two = column(out / "bed.csv", name)
        scale = np.max(np.abs(one))
        assert np.max(np.abs(one - two)) <= 0.01 * scale, (name, one, two)


@pytest.mark.engine
def test_kill_in_the_sintering_stage_and_resume_gives_the_same_bed_csv(reference_run, tmp_path):
    base, config, summary = reference_run
    out = tmp_path / "killed"
    env = dict(os.environ)
    command = [sys.executable, "-m", "sinterflow.cli", "bed", str(config), "--output", str(out)]
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    per_output = summary["steps_per_output"]
    log = out / "sinter" / "segment_01" / "log.liggghts"
    deadline = time.monotonic() + 300
    # kill as soon as the first restart file is complete (its step logged): on a fast machine the rest of the
    # stage takes well under a second, and a kill after the last output would leave nothing to resume
    while time.monotonic() < deadline and not (
            log.is_file() and any(step >= per_output for step, _ in deck.thermo_rows(log.read_text(errors="replace")))):
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "bed.csv").exists()
    resumed = subprocess.run([*command, "--resume"], env=env, capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    assert "sintering from the restart at t =" in resumed.stderr, "the kill must land inside the sintering stage"
    header, a = read_bed_csv(base / "a" / "bed.csv")
    _, b = read_bed_csv(out / "bed.csv")
    assert a.shape == b.shape
    np.testing.assert_array_equal(a[:2], b[:2])                  # up to the restart: the same outputs
    np.testing.assert_allclose(b, a, rtol=1e-3, atol=1e-12)      # after it: within round-off growth


@pytest.mark.engine
def test_early_shrinkage_of_a_gravity_free_packing_follows_the_affine_pair_estimate(tmp_path, engine):
    """A settled random layer sintered without gravity and with free sides: linear shrinkage ≈ δ/(2R) of the pair
    at the same time (the affine estimate) within 10 % while the pair's a/R < 0.3.

    A tenth of PA12's fluidity, so that a/R stays below 0.3 for 0.8 s (about 450 collision times): with the shipped
    value it passes 0.3 within 0.08 s, while the network is still responding to the first contacts."""
    from sinterflow.simulate import simulate_many

    slow = {"consistent": {"separation_distance": 5.96e-7, "fluidity": 2.72e-6}}
    config = write_config(tmp_path / "free.yaml", bed={"sintering_gravity": False}, t_end=0.8,
                          output_interval=0.1, parameters=slow)
    run(config, tmp_path / "free", engine, lateral="free")
    shrinkage = column(tmp_path / "free" / "bed.csv", "linear_shrinkage")
    cfg = load_config(config)
    pair = simulate_many([cfg.pair(radius=RADIUS)], t_end=0.8, output_interval=0.1, engine=engine)[0]
    affine = (pair.overlap - pair.overlap[0]) / (2.0 * RADIUS)
    early = (pair.neck_ratio < 0.3) & (pair.time_s > 0)
    assert early.sum() >= 4
    ratio = shrinkage[early] / affine[early]
    assert np.all(np.abs(ratio - 1.0) <= 0.10), (ratio, pair.neck_ratio[early])


def test_from_calibration_takes_the_posterior_mean_and_the_formulation(tmp_path):
    from sinterflow.bed.calibrated import calibrated_parameters

    (tmp_path / "posterior.csv").write_text("separation_distance,fluidity,weight\n")
    (tmp_path / "calibration.json").write_text(json.dumps({
        "formulation": "reference", "config_file": "x.yaml", "noise": {}, "engine_hash": "abc", "converged": True,
        "parameters": {"separation_distance": {"mean": 2.8e-7}, "fluidity": {"mean": 2.42}}}))
    overrides, note = calibrated_parameters(tmp_path)
    assert overrides == {"separation_distance": 2.8e-7, "fluidity": 2.42, "formulation": "reference"}
    assert note["engine_hash"] == "abc"
    plan = make_plan(load_config(write_config(tmp_path / "bed.yaml", bed={})), **overrides)
    assert plan.reference.formulation == "reference" and plan.reference.fluidity == 2.42
    (tmp_path / "calibration.json").write_text(json.dumps({
        "formulation": "consistent", "config_file": "x.yaml", "noise": {},
        "parameters": {"fluidity": {"mean": 2.7e-5}}}))
    with pytest.raises(ConfigError, match="separation_distance"):
        calibrated_parameters(tmp_path)


def _calibration_dir(path: Path, *, engine_hash: str, model_hash: str | None) -> Path:
    path.mkdir()
    (path / "posterior.csv").write_text("separation_distance,fluidity,weight\n")
    (path / "calibration.json").write_text(json.dumps({
        "formulation": "consistent", "config_file": "x.yaml", "noise": {}, "engine_hash": engine_hash,
        "engine": {"hash": engine_hash, "model_hash": model_hash}, "converged": True,
        "parameters": {"separation_distance": {"mean": 5.96e-7}, "fluidity": {"mean": 2.72e-5}}}))
    return path


def test_from_calibration_checks_the_contact_law_of_the_engine(tmp_path):
    """The serial and the MPI build of one law share a model hash (a calibration on the serial engine serves a bed on
    MPI ranks); another law is refused unless --allow-engine-change, which is recorded."""
    from sinterflow.bed.calibrated import calibrated_parameters, check_engine
    from sinterflow.engine.profile import Engine

    serial = Engine("/x/lmp", "aaaa", "3.8.0", ("sintering",), "cache", False, "law1")
    mpi = Engine("/x/lmp_mpi", "bbbb", "3.8.0", ("sintering",), "cache", True, "law1")
    other = Engine("/x/lmp_mpi", "cccc", "3.8.0", ("sintering",), "cache", True, "law2")
    _, note = calibrated_parameters(_calibration_dir(tmp_path / "cal", engine_hash="aaaa", model_hash="law1"))
    assert note["engine_model_hash"] == "law1"
    assert check_engine(note, serial, allow_change=False)["same"]
    assert check_engine(note, mpi, allow_change=False) == {
        "compared": "model_hash", "same": True, "allowed_change": False,
        "detail": "contact law law1 in the calibration, law1 in this engine"}
    with pytest.raises(ConfigError, match="another engine") as info:
        check_engine(note, other, allow_change=False)
    assert info.value.field == "engine" and "--allow-engine-change" in info.value.fix
    assert check_engine(note, other, allow_change=True)["allowed_change"]
    # a calibration (or an engine) without a model hash: the binaries must be the same
    _, old = calibrated_parameters(_calibration_dir(tmp_path / "old", engine_hash="aaaa", model_hash=None))
    assert check_engine(old, serial, allow_change=False)["compared"] == "engine_hash"
    with pytest.raises(ConfigError):
        check_engine(old, mpi, allow_change=False)


@pytest.mark.engine
def test_bed_refuses_a_calibration_of_another_law_before_the_engine_starts(tmp_path):
    from sinterflow.engine.profile import find_engine

    engine = find_engine()
    config = write_config(tmp_path / "bed.yaml", bed={})
    cal = _calibration_dir(tmp_path / "cal", engine_hash="0" * 16, model_hash="f" * 16)
    out = tmp_path / "out"
    result = subprocess.run([sys.executable, "-m", "sinterflow.cli", "bed", str(config), "-o", str(out),
                             "--from-calibration", str(cal)], capture_output=True, text=True, timeout=120)
    assert result.returncode != 0
    assert "Traceback" not in result.stderr
    assert "calibration.json" in result.stderr and "another engine" in result.stderr
    assert f"{engine.model_hash} in this engine" in result.stderr
    assert not (out / "deposit").exists()
    # the same calibration's engine: accepted (checked against the real engine's model hash)
    good = _calibration_dir(tmp_path / "good", engine_hash=engine.hash, model_hash=engine.model_hash)
    from sinterflow.bed.calibrated import calibrated_parameters, check_engine

    assert check_engine(calibrated_parameters(good)[1], find_engine(), allow_change=False)["same"]


def test_the_sintering_stage_steps_at_the_beds_own_fraction_of_the_collision_time(tmp_path):
    """Δt of a bed's sintering stage: at most bed.timestep_fraction (tc/100 by default) of the smallest radius
    class's collision time; outputs on exact steps."""
    import math

    for fraction, expected in ((None, 0.01), (0.005, 0.005)):
        bed = {"sizes": {"kind": "lognormal", "d50": 64.2e-6, "gsd": 1.25}, "particles": 50}
        if fraction is not None:
            bed["timestep_fraction"] = fraction
        cfg = load_config(write_config(tmp_path / f"dt{expected}.yaml", bed=bed))
        plan = make_plan(cfg)
        tc = min(p.collision_time for row in plan.matrix for p in row)
        assert plan.dt <= expected * tc * (1 + 1e-12)
        assert plan.dt > expected * tc * (1 - 1.0 / plan.steps_per_output) * (1 - 1e-12)
        assert math.isclose(plan.dt * plan.steps_per_output, cfg.output_interval, rel_tol=1e-12)


def _final(out: Path) -> tuple[float, float]:
    return column(out / "bed.csv", "packing_fraction")[-1], column(out / "bed.csv", "linear_shrinkage")[-1]


@pytest.mark.engine
@pytest.mark.slow
def test_halving_the_time_step_leaves_the_layers_statistics_unchanged(reference_run, engine, tmp_path):
    """A sintering layer is chaotic, so the time step is checked on its statistics: 12 realisations of the same
    settled layer (every particle moved by 1e-9 m) at the default tc/100 and 12 at tc/200.  The ensemble means of
    the final packing fraction and shrinkage agree within 3 standard errors of their difference, and that error is
    small enough (<= 7e-3) for the check to see a bias of 2e-2.  Measured (1 s): packing fraction 0.6818 ± 0.0025
    and 0.6771 ± 0.0044, shrinkage 0.174 ± 0.003 and 0.170 ± 0.004 (mean ± standard error; about one standard
    error apart).  A single trajectory is not Δt-convergent: the perturbation alone moves the final packing
    fraction by up to 2e-2 (README, "Powder beds")."""
    from sinterflow.bed.ensemble import difference, ensemble

    base, config, _ = reference_run
    count = 12
    finals = {}
    for fraction in (0.01, 0.005):
        data = yaml.safe_load(config.read_text())
        data["bed"]["timestep_fraction"] = fraction
        path = tmp_path / f"dt_{fraction}.yaml"
        path.write_text(yaml.safe_dump(data))
        values = [_final(base / "a")] if fraction == 0.01 else []         # the reference run is realisation 0
        for seed in range(len(values), count):
            out = _sinter_settled(path, base / "a" / deck.SETTLED_DATA, tmp_path / f"r_{fraction}_{seed}", engine,
                                  seed=seed)
            values.append(_final(out))
        finals[fraction] = np.array(values)
    for k, name in enumerate(("packing_fraction", "linear_shrinkage")):
        coarse, fine = ensemble(finals[0.01][:, k]), ensemble(finals[0.005][:, k])
        diff, se = difference(coarse, fine)
        assert se <= 7e-3, (name, coarse, fine)
        assert abs(diff) <= 3.0 * se, (name, diff, se, coarse, fine)
        assert coarse["sd"] > 0.0                                        # the realisations differ (chaos)


def test_a_perturbed_realisation_moves_every_particle_by_the_amplitude_and_keeps_the_reference(tmp_path):
    from sinterflow.bed.ensemble import perturbed_layer, read_data_positions, write_perturbed

    rng = np.random.default_rng(5)
    positions = rng.uniform(0.0, 3e-4, size=(50, 3))
    layout = deck.Layout(radii=np.full(50, RADIUS), types=np.ones(50, dtype=int), class_radii=np.array([RADIUS]),
                         box=np.array([[0.0, 3e-4], [0.0, 3e-4], [0.0, 6e-4]]))
    source = tmp_path / "settled.data"
    source.write_text(deck.data_file(positions, layout, 1000.0, "settled layer"))
    np.testing.assert_array_equal(read_data_positions(source), positions)
    write_perturbed(source, tmp_path / "r0.data", layout, 1000.0, 0)
    assert (tmp_path / "r0.data").read_text() == source.read_text()
    write_perturbed(source, tmp_path / "r3.data", layout, 1000.0, 3)
    moved = read_data_positions(tmp_path / "r3.data") - positions
    np.testing.assert_allclose(np.linalg.norm(moved, axis=1), 1e-9, rtol=1e-6)
    assert np.all(np.abs(moved.mean(axis=0)) < 5e-10)                    # random directions, no common drift
    from sinterflow.errors import OutputError

    for bad in (b"\xff\xfe not a data file", b"", source.read_bytes().replace(b"Atoms", b"Atomz"),
                source.read_bytes().rsplit(b"\n", 2)[0] + b"\n",                     # a particle short
                source.read_bytes().replace(b" 1000 ", b" 1000 inf ", 1)):
        broken = tmp_path / "broken.data"
        broken.write_bytes(bad)
        with pytest.raises(OutputError, match="broken.data"):
            write_perturbed(broken, tmp_path / "never.data", layout, 1000.0, 1)
        assert not (tmp_path / "never.data").exists()
    again = perturbed_layer(positions, 3)
    np.testing.assert_array_equal(again, perturbed_layer(positions, 3))  # seeded
    assert not np.array_equal(again, perturbed_layer(positions, 4))


@pytest.mark.engine
def test_realisations_give_each_run_and_the_ensembles_statistics(tmp_path, run_cli):
    """bed.realisations: 3 sintering runs of the settled layer (the layer itself and 2 with every particle moved
    by 1e-9 m): each has its bed.csv, realisations.csv gives their mean, sd and standard error per output, the
    summary the final ones; then --resume of the finished run runs no engine and gives the same files."""
    from sinterflow.bed.ensemble import read_data_positions
    from sinterflow.bed.figures import read_bed_table

    config = write_config(tmp_path / "ens.yaml", bed={"realisations": 3}, t_end=0.5)
    out = tmp_path / "out"
    result = run_cli("bed", str(config), "--output", str(out), timeout=600)
    assert result.returncode == 0, result.stderr
    assert "realisation 2 of 2" in result.stderr
    assert "3 realisations of the settled layer: final packing fraction" in result.stdout, result.stdout
    tables = [read_bed_table(out / "bed.csv")] + [read_bed_table(out / "realisations" / f"r{k:03d}" / "bed.csv")
                                                  for k in (1, 2)]
    moved = read_data_positions(out / "realisations" / "r002" / deck.SETTLED_DATA) - \
        read_data_positions(out / deck.SETTLED_DATA)
    np.testing.assert_allclose(np.linalg.norm(moved, axis=1), 1e-9, rtol=1e-5)
    phi = np.array([t["packing_fraction"] for t in tables])
    np.testing.assert_allclose(phi[:, 0], phi[0, 0], rtol=1e-5)     # the same settled layer (to 1e-9 m)...
    assert len({round(v, 9) for v in phi[:, -1]}) == 3               # ...sintered into three different layers
    ens = read_bed_table(out / "realisations.csv")
    np.testing.assert_allclose(ens["packing_fraction_mean"], phi.mean(axis=0), rtol=1e-9)
    np.testing.assert_allclose(ens["packing_fraction_sd"], phi.std(axis=0, ddof=1), rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(ens["packing_fraction_se"], phi.std(axis=0, ddof=1) / np.sqrt(3), rtol=1e-6,
                               atol=1e-12)
    assert "[s]" in (out / "realisations.csv").read_text().splitlines()[1]
    summary = json.loads((out / "summary.json").read_text())
    final = summary["realisations"]["final"]["packing_fraction"]
    assert final["n"] == 3 and final["mean"] == pytest.approx(phi[:, -1].mean(), rel=1e-9)
    assert (out / "figures" / "realisations.png").is_file()
    assert json.loads((out / "realisations" / "r001" / "summary.json").read_text())["realisation"]["index"] == 1
    before = (out / "realisations.csv").read_bytes()
    again = run_cli("bed", str(config), "--output", str(out), "--resume", timeout=600)
    assert again.returncode == 0, again.stderr
    assert "sintering from" not in again.stderr and "depositing" not in again.stderr, again.stderr
    assert (out / "realisations.csv").read_bytes() == before


@pytest.mark.engine
def test_kill_in_a_realisation_and_resume_continues_it(tmp_path):
    """kill -9 while realisation 1 sinters, then --resume: the layer itself is not run again, realisation 1
    continues from its last complete restart file, and its bed.csv equals an uninterrupted one within the
    restart's round-off (as for the layer itself)."""
    from sinterflow.bed.figures import read_bed_table

    config = write_config(tmp_path / "ens.yaml", bed={"realisations": 2}, t_end=1.0)
    out = tmp_path / "killed"
    command = [sys.executable, "-m", "sinterflow.cli", "bed", str(config), "--output", str(out)]
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    plan = make_plan(load_config(config))
    log = out / "realisations" / "r001" / "sinter" / "segment_01" / "log.liggghts"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and not (
            log.is_file() and any(step >= plan.steps_per_output
                                  for step, _ in deck.thermo_rows(log.read_text(errors="replace")))):
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "summary.json").exists() and not (out / "realisations.csv").exists()
    layer_log = (out / "sinter" / "segment_01" / "log.liggghts").read_bytes()
    resumed = subprocess.run([*command, "--resume"], capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    assert "realisation 1 of 1" in resumed.stderr and "its restart at t =" in resumed.stderr, resumed.stderr
    assert (out / "sinter" / "segment_01" / "log.liggghts").read_bytes() == layer_log    # not run again
    assert not (out / "sinter" / "segment_02").exists()
    whole = tmp_path / "whole"
    subprocess.run([sys.executable, "-m", "sinterflow.cli", "bed", str(config), "--output", str(whole)],
                   capture_output=True, text=True, timeout=600, check=True)
    a = read_bed_table(whole / "realisations" / "r001" / "bed.csv")
    b = read_bed_table(out / "realisations" / "r001" / "bed.csv")
    np.testing.assert_array_equal(a["packing_fraction"][:2], b["packing_fraction"][:2])
    for name in ("packing_fraction", "linear_shrinkage", "neck_ratio_mean"):
        np.testing.assert_allclose(b[name], a[name], rtol=1e-3, atol=1e-12)
