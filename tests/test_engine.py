"""The sintering model inside LIGGGHTS against the independent implementation and the analytic law."""

from __future__ import annotations

import numpy as np
import pytest

from sinterflow import materials
from sinterflow.config import load_config
from sinterflow.paths import CONFIGS_DIR
from sinterflow.physics import analytic
from sinterflow.physics.contact import integrate_pair
from sinterflow.physics.parameters import make_pair_parameters, step_schedule
from sinterflow.simulate import simulate_many

pytestmark = pytest.mark.engine


def reference_pair():
    return load_config(CONFIGS_DIR / "reference_pair.yaml").pair()


def test_reference_formulation_matches_independent_integrator(engine):
    """Spec 4: engine and plain-Python law agree over 20 s (README: within 1e-13 in a/R; measured 2e-15)."""
    params = reference_pair()
    curve = simulate_many([params], t_end=20.0, output_interval=1 / 6, engine=engine)[0]
    check = integrate_pair(params, t_end=20.0, output_interval=1 / 6)
    assert curve.time_s[-1] == pytest.approx(20.0)
    np.testing.assert_allclose(curve.time_s, check["time_s"], rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(curve.neck_ratio - check["neck_ratio"])) < 1e-13
    # the sanity figure of spec 3a: a/R ~ 0.163 at t = 1 s (C1 = 0.1, delta_c = 1e-7 m)
    k = int(np.argmin(np.abs(curve.time_s - 1.0)))
    assert curve.neck_ratio[k] == pytest.approx(0.1629, abs=1e-4)
    # the regime sequence is 1 -> 2 -> 3 and never goes back
    assert np.all(np.diff(curve.regime) >= 0)
    assert set(np.unique(curve.regime)) <= {1, 2, 3}


def test_reference_sanity_formula_in_regime_two(engine):
    """Spec 3a: in regime 2 delta ~ (2R*)^(2/7) 8^(-5/7) R* K t^(2/7) (measured within 0.33 %)."""
    params = reference_pair()
    curve = simulate_many([params], t_end=1.0, output_interval=1 / 6, engine=engine)[0]
    r_star = params.radius / 2
    k_visc = ((63 * np.pi**3 / 16) ** (2 / 7) * (params.separation_distance / r_star) ** (2 / 7)
              * (params.fluidity * params.surface_tension / r_star) ** (2 / 7))
    t = curve.time_s[1:]
    delta = (2 * r_star) ** (2 / 7) * 8 ** (-5 / 7) * r_star * k_visc * t ** (2 / 7)
    expected = np.sqrt(delta / params.radius)
    np.testing.assert_allclose(curve.neck_ratio[1:], expected, rtol=4e-3)


@pytest.mark.parametrize("material,radius,fluidity,separation", [
    ("PA12", 32.1e-6, 2.7e-5, 6.5e-7),
    ("PS", 30.0e-6, 5.0e-5, 1.0e-6),
    ("PEEK", 25.0e-6, 1.0e-5, 4.5e-7),
])
def test_consistent_formulation_follows_analytic_law(engine, material, radius, fluidity, separation):
    """Spec 3b: the pair follows max(a0, a1, a2) from the first output to the plateau (README: within 0.06 %;
    measured 0.048-0.061 %)."""
    values = materials.material(material)
    params = make_pair_parameters(radius=radius, system=materials.system_defaults(), material=values,
                                  fluidity=fluidity, separation_distance=separation, formulation="consistent")
    t_vis, _ = analytic.viscous_transition(radius, fluidity, separation, values["surface_tension"])
    t_end = 20.0 if material != "PS" else 10.0
    interval = t_end / 120
    curve = simulate_many([params], t_end=t_end, output_interval=interval, engine=engine)[0]
    expected = analytic.three_stage_neck_ratio(curve.time_s, radius, values["compliance"],
                                               values["surface_tension"], fluidity, separation, plateau=None)
    plateau = float(np.sqrt(curve.fluid_limit_overlap / radius))
    expected = np.minimum(expected, plateau)
    t = curve.time_s
    assert t_vis < t_end  # the curve crosses all three stages
    # from the first output (here 50-120 collision times in) to the plateau
    rel = np.abs(curve.neck_ratio[1:] - expected[1:]) / expected[1:]
    assert np.max(rel) < 7e-4, f"max relative deviation {np.max(rel):.4f} at t = {t[1 + np.argmax(rel)]:.3g} s"
    assert curve.neck_ratio[-1] == pytest.approx(plateau, rel=3e-5)   # measured <= 1.8e-5
    assert 3 in curve.regime and 2 in curve.regime


def test_automatic_time_step_is_converged(engine):
    """The default steps (tc/50 for the first 100 collision times, then tc/20) against both halved: a/R within
    1.5e-5 for PA12 (measured 1.2e-5, README "Speed"); the later step is the larger one, and the run takes
    fewer steps than one at tc/50 throughout."""
    base = load_config(CONFIGS_DIR / "pa12_virgin.yaml").pair()
    fine = base.halved_steps()
    constant = base.with_values(late_timestep_fraction=None)
    coarse_curve, fine_curve, constant_curve = simulate_many([base, fine, constant], t_end=20.0,
                                                              output_interval=1 / 6, engine=engine)
    coarse, halved = coarse_curve.info["schedule"], fine_curve.info["schedule"]
    assert halved["timestep_s"] < 0.51 * coarse["timestep_s"]
    assert halved["late_timestep_s"] < 0.51 * coarse["late_timestep_s"]
    assert coarse["late_timestep_s"] > 2.9 * coarse["timestep_s"]
    assert coarse["timestep_s"] <= base.timestep_fraction * base.collision_time
    assert coarse["late_timestep_s"] <= base.late_timestep_fraction * base.collision_time
    assert coarse["late_from_output"] * (1 / 6) >= base.early_collision_times * base.collision_time
    assert constant_curve.info["schedule"]["late_timestep_s"] is None
    assert fine_curve.steps > 1.9 * coarse_curve.steps
    assert constant_curve.steps > 2.2 * coarse_curve.steps
    assert np.max(np.abs(coarse_curve.neck_ratio - fine_curve.neck_ratio)) < 1.5e-5
    assert np.max(np.abs(coarse_curve.neck_ratio - constant_curve.neck_ratio)) < 1.5e-5


@pytest.mark.parametrize("ratio,measured", [(30.0, 1.03e-5), (100.0, 1.74e-5)])
def test_stiff_unloading_keeps_a_stable_step(engine, ratio, measured):
    """k2max = 30 k1 and 100 k1 (every shipped config has 10): the late step tc/20 alone ran unstable there (the
    merging PA12 pair ended at a/R 1.506 instead of 1.530, and 0.937 instead of 1.512); with every step at most
    tc2/5 (tc2 the collision time at k2max) halving the steps changes a/R by at most 1e-4 (measured 1.0e-5 and
    1.7e-5), and the engine equals the numpy integrator on the same steps."""
    cfg = load_config(CONFIGS_DIR / "pa12_merging.yaml", need_data=False)
    base = cfg.pair().with_values(unloading_ratio=ratio)
    coarse, fine = simulate_many([base, base.halved_steps()], t_end=cfg.t_end, output_interval=cfg.output_interval,
                                 engine=engine)
    assert np.max(np.abs(coarse.neck_ratio - fine.neck_ratio)) <= 1.5 * measured
    assert coarse.neck_ratio[-1] > 1.5    # merged: the unstable runs ended far below
    check = integrate_pair(base, t_end=cfg.t_end, output_interval=cfg.output_interval)
    assert np.max(np.abs(check["neck_ratio"] - coarse.neck_ratio)) < 5e-14


def test_batch_equals_single_runs(engine, tmp_path):
    """Many pairs in one deck give bitwise the curves of separate runs."""
    base = load_config(CONFIGS_DIR / "pa12_virgin.yaml").pair()
    sets = [base.with_values(fluidity=base.fluidity * f, separation_distance=base.separation_distance * g)
            for f, g in ((1, 1), (0.5, 2), (2, 0.5), (1.3, 1.1))]
    batch = simulate_many(sets, t_end=10.0, output_interval=1 / 6, engine=engine, run_dir=tmp_path / "batch")
    assert all(c.info["pairs_in_launch"] == 4 for c in batch)
    for k, params in enumerate(sets):
        single = simulate_many([params], t_end=10.0, output_interval=1 / 6, engine=engine,
                               run_dir=tmp_path / f"single{k}")[0]
        assert single.info["pairs_in_launch"] == 1
        np.testing.assert_array_equal(batch[k].neck_ratio, single.neck_ratio)
        np.testing.assert_array_equal(batch[k].plastic_overlap, single.plastic_overlap)
    # different parameters give different curves: the batch is not one curve copied
    assert not np.array_equal(batch[0].neck_ratio, batch[1].neck_ratio)
    # the batch holds pairs that come to rest at different times and one that never does (C1 halved)
    rest = [c.info["unchanging"] and c.info["unchanging"]["from_s"] for c in batch]
    assert rest[1] is None and rest[0] is not None and rest[2] is not None and rest[0] != rest[2]
    # a pair at rest is parked (no contact, no cost) while the others run on: the launch's dump has its contact up
    # to its rest output and none after it; the pair that never rests is in contact at every output
    from sinterflow.decks.pairs import read_pairs

    outputs = len(batch[0].time_s)
    contact = read_pairs(tmp_path / "batch", len(sets), outputs)["in_contact"]
    for k, curve in enumerate(batch):
        if rest[k] is None:
            assert contact[k].all()
            continue
        at = int(np.argmin(np.abs(curve.time_s - rest[k])))
        assert contact[k][:at + 1].all() and not contact[k][at + 1:].any()


def test_parked_pair_at_rest_under_a_residual_force_stays_parked(engine, tmp_path):
    """A reference-formulation PS pair (the fast, large-δc corner of the ps_r30 box) comes to rest with its
    particles pressed by ±1e-6 N (δp held at the fluid limit): parked, it leaves the integrated group, so that
    its last step's force cannot fling it out of the box while the other pair runs on (it did, and the run
    ended with a division by zero in the rest test); both curves equal their single runs bit for bit."""
    cfg = load_config(CONFIGS_DIR / "ps_r30.yaml")
    base = cfg.pair(formulation="reference")
    sets = [base, base.with_values(fluidity=652.6157720172162, separation_distance=2.1309239405338267e-06)]
    batch = simulate_many(sets, t_end=cfg.t_end, output_interval=cfg.output_interval, engine=engine,
                          run_dir=tmp_path / "batch")
    assert batch[1].info["unchanging"]["from_s"] < batch[0].info["unchanging"]["from_s"]
    log = (tmp_path / "batch" / "log.liggghts").read_text()
    counts = {int(line.split()[1]) for line in log.splitlines()
              if len(line.split()) == 2 and all(w.isdigit() for w in line.split())}
    assert counts == {4}, counts                     # thermo: no atom lost
    for k, params in enumerate(sets):
        single = simulate_many([params], t_end=cfg.t_end, output_interval=cfg.output_interval, engine=engine,
                               run_dir=tmp_path / f"single{k}")[0]
        np.testing.assert_array_equal(batch[k].neck_ratio, single.neck_ratio)


def _at_rest_output(curve) -> int:
    """The first output whose overlap is within 1e-12 D of the output before (from a full run)."""
    moved = np.abs(np.diff(curve.overlap)) / curve.params.diameter
    return int(np.nonzero(moved <= 1e-12)[0][0]) + 1


PAIR_CONFIGS = sorted(p.stem for p in CONFIGS_DIR.glob("*.yaml")
                      if (lambda c: c.packing is None and c.bed is None)(load_config(p, need_data=False)))


# max |Δ a/R| of the default steps against both halved, measured (`make bench`, rows "dt convergence"; README
# "Speed"); each config is checked at 1.5 times its figure, and never above the 1e-4
HALVING_MEASURED = {"pa12_aged1": 1.29e-5, "pa12_aged2": 1.12e-5, "pa12_layer": 2.42e-5, "pa12_merging": 3.28e-5,
                    "pa12_virgin": 1.19e-5, "peek_450pf": 4.35e-6, "pek_hp3": 4.94e-6, "ps_laser": 2.09e-5,
                    "ps_r30": 3.09e-5, "ps_r60": 7.22e-5, "reference_pair": 1.13e-5}


@pytest.mark.parametrize("name", PAIR_CONFIGS)
def test_every_shipped_config_is_converged_in_its_time_steps(engine, name):
    """Halving both time steps (tc/50 then tc/20) changes a/R by at most 1e-4 at every output of every shipped
    pair config (measured: 7.2e-5 for ps_r60, <= 3.3e-5 for the others; a config without a figure fails); the
    engine agrees with the numpy integrator on the same steps."""
    cfg = load_config(CONFIGS_DIR / f"{name}.yaml", need_data=False)
    base = cfg.pair()
    coarse, fine = simulate_many([base, base.halved_steps()], t_end=cfg.t_end, output_interval=cfg.output_interval,
                                 engine=engine)
    assert np.max(np.abs(coarse.neck_ratio - fine.neck_ratio)) <= min(1e-4, 1.5 * HALVING_MEASURED[name])
    check = integrate_pair(base, t_end=cfg.t_end, output_interval=cfg.output_interval)
    # README: the engine equals the numpy integrator with the same schedule to 1.8e-14 (pa12_merging, which
    # merges to a/R = 1.59; the others to 8e-16)
    assert np.max(np.abs(check["neck_ratio"] - coarse.neck_ratio)) < 5e-14


@pytest.mark.parametrize("name", PAIR_CONFIGS)
def test_halting_at_rest_repeats_what_the_engine_would_compute(engine, tmp_path, name):
    """Every shipped pair config: a run that stops once the pair is at rest (fully merged) gives the full run's
    curve within 1e-12 (bitwise up to the stop), stops at the first output after full merging whose overlap did
    not move over the interval, runs fewer steps and says so."""
    from sinterflow.decks.pairs import can_rest
    from sinterflow.physics import law

    cfg = load_config(CONFIGS_DIR / f"{name}.yaml", need_data=False)
    params = cfg.pair()
    halted = simulate_many([params], t_end=cfg.t_end, output_interval=cfg.output_interval, engine=engine,
                           run_dir=tmp_path / "halted")[0]
    full = simulate_many([params], t_end=cfg.t_end, output_interval=cfg.output_interval, engine=engine,
                         halt=False, run_dir=tmp_path / "full")[0]
    assert full.info["unchanging"] is None
    for column in ("neck_ratio", "plastic_overlap", "overlap", "normal_force", "regime"):
        assert np.max(np.abs(getattr(halted, column) - getattr(full, column))) <= 1e-12 * (
            params.diameter if column in ("plastic_overlap", "overlap") else 1.0), column
    merged = np.nonzero(full.plastic_overlap >= law.MERGED_FRACTION * full.fluid_limit_overlap)[0]
    if not len(merged) or not can_rest(params):   # not merged within t_end, or a law that changes in time
        assert halted.info["unchanging"] is None and halted.steps == full.steps
        np.testing.assert_array_equal(halted.neck_ratio, full.neck_ratio)
        return
    rest = _at_rest_output(full)
    assert merged[0] <= rest <= merged[0] + 2
    assert halted.info["unchanging"]["from_s"] == pytest.approx(full.time_s[rest], abs=1e-12)
    np.testing.assert_array_equal(halted.neck_ratio[:rest + 1], full.neck_ratio[:rest + 1])
    schedule = step_schedule(params, cfg.t_end, cfg.output_interval)
    assert full.steps == schedule.step_at(schedule.outputs)
    assert halted.steps == schedule.step_at(rest) < full.steps
    assert "at rest from t =" in halted.info["unchanging"]["about"]
    assert f"pair 1 {halted.steps}" in (tmp_path / "halted" / "log.liggghts").read_text()


def test_batch_with_different_radii_groups_launches(engine, tmp_path):
    """Parameter sets with different time grids run in separate launches, in input order."""
    base = load_config(CONFIGS_DIR / "pa12_virgin.yaml").pair()
    sets = [base, base.with_values(radius=2 * base.radius), base.with_values(fluidity=2 * base.fluidity)]
    curves = simulate_many(sets, t_end=2.0, output_interval=1 / 6, engine=engine, run_dir=tmp_path)
    assert [c.params for c in curves] == sets
    assert curves[0].info["pairs_in_launch"] == 2 and curves[1].info["pairs_in_launch"] == 1
    assert curves[1].neck_ratio[-1] < curves[0].neck_ratio[-1]  # larger particles sinter more slowly


def test_regime_change_time_between_outputs(engine):
    """t_vis located between outputs lies in the output interval of a run that writes 100 times more often, in
    which the switch is seen first (measured: 0.35 % and 0.011 % of t_vis from that output)."""
    cfg = load_config(CONFIGS_DIR / "pa12_virgin.yaml")
    for formulation in ("reference", "consistent"):
        params = cfg.pair(formulation=formulation)
        coarse, fine = simulate_many([params], t_end=2.0, output_interval=1 / 6, engine=engine)[0], \
            simulate_many([params], t_end=2.0, output_interval=1 / 600, engine=engine)[0]
        t_coarse = coarse.characteristic_times()["t_vis_s"]
        t_fine = fine.characteristic_times()["t_vis_first_output_s"]
        assert t_fine - 1 / 600 - 2e-4 * t_fine <= t_coarse <= t_fine + 2e-4 * t_fine


@pytest.mark.parametrize("config,ratio", [("reference_pair.yaml", 0.5), ("reference_pair.yaml", 2.0),
                                          ("pa12_virgin.yaml", 0.5)])
def test_unequal_radii_match_independent_integrator(engine, config, ratio):
    """R1 != R2 (R* = R1 R2/(R1 + R2), D = 2R*): engine and numpy law agree as for equal spheres (measured
    <= 1.7e-14 in a/D over 20 s), and the unequal pair differs from the equal one."""
    cfg = load_config(CONFIGS_DIR / config)
    equal = cfg.pair()
    params = cfg.pair(radius2=equal.radius * ratio)
    assert params.diameter == pytest.approx(2 * equal.radius * ratio / (1 + ratio), rel=1e-15)
    curve = simulate_many([params], t_end=20.0, output_interval=1 / 6, engine=engine)[0]
    check = integrate_pair(params, t_end=20.0, output_interval=1 / 6)
    assert np.max(np.abs(curve.neck_ratio - check["neck_ratio"])) < 1e-13
    np.testing.assert_allclose(curve.contact_radius, check["neck_radius"], rtol=1e-12, atol=1e-18)
    assert np.allclose(curve.neck_ratio_min, curve.contact_radius / min(equal.radius, equal.radius * ratio))
    assert not np.allclose(curve.neck_ratio, simulate_many([equal], t_end=20.0, output_interval=1 / 6,
                                                           engine=engine)[0].neck_ratio, atol=1e-3)


@pytest.mark.parametrize("formulation,order_effect", [("reference", 4.1e-3), ("consistent", 3.8e-4)])
def test_unloading_stiffness_after_the_loading_branch(engine, formulation, order_effect):
    """Issue 10: k2hat is computed from delta_p after the loading-branch update (the published order).

    A degenerate pair (no sintering, C1 = 1e-12; restitution 0.9, plasticity depth 0.01, dt = tc/10) bounces
    on the loading branch, where the order matters: the numpy law in the other order differs by 4.1e-3
    (reference) and 3.8e-4 (consistent) in a/R, while the engine equals the numpy law in the published order.
    The stiff bound on the step (tc2/5 = tc/15.8 at e = 0.9) is lifted: this pair never reaches k2max.
    """
    base = load_config(CONFIGS_DIR / "reference_pair.yaml").pair()
    params = base.with_values(formulation=formulation, fluidity=1e-12, timestep_fraction=0.1, restitution=0.9,
                              plasticity_depth=0.01, stiff_timestep_fraction=1.0)
    curve = simulate_many([params], t_end=0.3, output_interval=0.01, engine=engine)[0]
    published = integrate_pair(params, t_end=0.3, output_interval=0.01)
    other = integrate_pair(params, t_end=0.3, output_interval=0.01, published_order=False)
    assert np.max(np.abs(published["neck_ratio"] - other["neck_ratio"])) == pytest.approx(order_effect, rel=0.05)
    assert np.max(np.abs(curve.neck_ratio - published["neck_ratio"])) < 1e-12


@pytest.mark.parametrize("value", ["2", "0.5", "-1"])
def test_engine_rejects_an_unknown_formulation_index(engine, tmp_path, value):
    """The formulation is an index (0 reference, 1 consistent); the C++ model stops on any other value."""
    from sinterflow.decks.pairs import DECK_NAME, render_deck
    from sinterflow.engine.run import run_deck
    from sinterflow.errors import EngineError
    from sinterflow.physics.parameters import time_grid

    params = reference_pair()
    dt, per_output, outputs = time_grid(params, 0.1, 0.1)
    deck = render_deck([params], dt=dt, steps_per_output=per_output, outputs=outputs)
    marker = "sinterFormulation peratomtypepair 1 0"
    assert deck.count(marker) == 1
    (tmp_path / DECK_NAME).write_text(deck.replace(marker, f"sinterFormulation peratomtypepair 1 {value}"))
    with pytest.raises(EngineError) as info:
        run_deck(engine, tmp_path, DECK_NAME, timeout_s=60)
    text = str(info.value)
    if value == "-1":   # below the property's bounds: LIGGGHTS' own range check
        assert "sinterFormulation requires values between 0 and" in text
    else:
        assert f"model sintering: sinterFormulation for atom types 1 1 is {value}; it must be 0 (reference) or " \
               "1 (consistent)" in text
