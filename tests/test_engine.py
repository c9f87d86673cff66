"""The sintering model inside LIGGGHTS against the independent implementation and the analytic law."""

from __future__ import annotations

import numpy as np
import pytest

from sinterflow import materials
from sinterflow.config import load_config
from sinterflow.paths import CONFIGS_DIR
from sinterflow.physics import analytic
from sinterflow.physics.contact import integrate_pair
from sinterflow.physics.parameters import make_pair_parameters
from sinterflow.simulate import simulate_many

pytestmark = pytest.mark.engine


def reference_pair():
    return load_config(CONFIGS_DIR / "reference_pair.yaml").pair()


def test_reference_formulation_matches_independent_integrator(engine):
    """Spec 4: engine and plain-Python law agree within 2e-3 in a/R over 20 s."""
    params = reference_pair()
    curve = simulate_many([params], t_end=20.0, output_interval=1 / 6, engine=engine)[0]
    check = integrate_pair(params, t_end=20.0, output_interval=1 / 6)
    assert curve.time_s[-1] == pytest.approx(20.0)
    np.testing.assert_allclose(curve.time_s, check["time_s"], rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(curve.neck_ratio - check["neck_ratio"])) < 2e-3
    # the sanity figure of spec 3a: a/R ~ 0.163 at t = 1 s (C1 = 0.1, delta_c = 1e-7 m)
    k = int(np.argmin(np.abs(curve.time_s - 1.0)))
    assert curve.neck_ratio[k] == pytest.approx(0.163, abs=1e-3)
    # the regime sequence is 1 -> 2 -> 3 and never goes back
    assert np.all(np.diff(curve.regime) >= 0)
    assert set(np.unique(curve.regime)) <= {1, 2, 3}


def test_reference_sanity_formula_in_regime_two(engine):
    """Spec 3a: in regime 2 delta ~ (2R*)^(2/7) 8^(-5/7) R* K t^(2/7)."""
    params = reference_pair()
    curve = simulate_many([params], t_end=1.0, output_interval=1 / 6, engine=engine)[0]
    r_star = params.radius / 2
    k_visc = ((63 * np.pi**3 / 16) ** (2 / 7) * (params.separation_distance / r_star) ** (2 / 7)
              * (params.fluidity * params.surface_tension / r_star) ** (2 / 7))
    t = curve.time_s[1:]
    delta = (2 * r_star) ** (2 / 7) * 8 ** (-5 / 7) * r_star * k_visc * t ** (2 / 7)
    expected = np.sqrt(delta / params.radius)
    np.testing.assert_allclose(curve.neck_ratio[1:], expected, rtol=0.01)


@pytest.mark.parametrize("material,radius,fluidity,separation", [
    ("PA12", 32.1e-6, 2.7e-5, 6.5e-7),
    ("PS", 30.0e-6, 5.0e-5, 1.0e-6),
    ("PEEK", 25.0e-6, 1.0e-5, 4.5e-7),
])
def test_consistent_formulation_follows_analytic_law(engine, material, radius, fluidity, separation):
    """Spec 3b: the pair follows max(a0, a1, a2) within 2 % in a/R from the first outputs to the plateau."""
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
    assert np.max(rel) < 0.02, f"max relative deviation {np.max(rel):.4f} at t = {t[1 + np.argmax(rel)]:.3g} s"
    assert curve.neck_ratio[-1] == pytest.approx(plateau, rel=1e-3)
    assert 3 in curve.regime and 2 in curve.regime


def test_automatic_time_step_is_converged(engine):
    """Spec 4: halving dt = tc/50 changes a/R by less than 1e-4."""
    base = load_config(CONFIGS_DIR / "pa12_virgin.yaml").pair()
    fine = base.with_values(timestep_fraction=base.timestep_fraction / 2)
    coarse_curve, fine_curve = simulate_many([base, fine], t_end=20.0, output_interval=1 / 6, engine=engine)
    assert fine_curve.dt < 0.51 * coarse_curve.dt
    assert fine_curve.steps > 1.9 * coarse_curve.steps
    assert np.max(np.abs(coarse_curve.neck_ratio - fine_curve.neck_ratio)) < 1e-4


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


def test_batch_with_different_radii_groups_launches(engine, tmp_path):
    """Parameter sets with different time grids run in separate launches, in input order."""
    base = load_config(CONFIGS_DIR / "pa12_virgin.yaml").pair()
    sets = [base, base.with_values(radius=2 * base.radius), base.with_values(fluidity=2 * base.fluidity)]
    curves = simulate_many(sets, t_end=2.0, output_interval=1 / 6, engine=engine, run_dir=tmp_path)
    assert [c.params for c in curves] == sets
    assert curves[0].info["pairs_in_launch"] == 2 and curves[1].info["pairs_in_launch"] == 1
    assert curves[1].neck_ratio[-1] < curves[0].neck_ratio[-1]  # larger particles sinter more slowly


def test_regime_change_time_between_outputs(engine):
    """t_vis located between outputs agrees with a run that writes 100 times more often."""
    cfg = load_config(CONFIGS_DIR / "pa12_virgin.yaml")
    for formulation in ("reference", "consistent"):
        params = cfg.pair(formulation=formulation)
        coarse, fine = simulate_many([params], t_end=2.0, output_interval=1 / 6, engine=engine)[0], \
            simulate_many([params], t_end=2.0, output_interval=1 / 600, engine=engine)[0]
        t_coarse = coarse.characteristic_times()["t_vis_s"]
        t_fine = fine.characteristic_times()["t_vis_first_output_s"]
        assert t_coarse == pytest.approx(t_fine, abs=2 / 600 + 0.01 * t_fine)
