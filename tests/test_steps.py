"""The time steps of a pair run (sinterflow.physics.parameters): fractions of tc and the stiff bound at k2max."""

from __future__ import annotations

import math

import pytest

from sinterflow.config import load_config
from sinterflow.paths import CONFIGS_DIR
from sinterflow.physics.parameters import STIFF_TIMESTEP_FRACTION, step_schedule, time_grid

PAIR = sorted(p.stem for p in CONFIGS_DIR.glob("*.yaml") if load_config(p, need_data=False).packing is None)


def _stiff_time(p):
    """tc2 from spec 2 written out: pi / sqrt(k / m_red - (gamma_n / (2 m_red))^2), m_red = m/2, k the stiffer of
    k2max and kc."""
    m = p.pair_mass
    k = max(p.unloading_ratio, p.cohesion_ratio) * p.loading_stiffness
    return math.pi / math.sqrt(k / (m / 2) - (p.damping / m) ** 2)


@pytest.mark.parametrize("name", PAIR)
def test_shipped_steps_are_fractions_of_tc_alone(name):
    """k2max = 10 k1 in every shipped config: the stiff bound tc2/5 = tc/19.3 is looser than tc/50 and tc/20, so
    the steps are exactly what the fractions of tc give (every shipped curve is unchanged by the bound)."""
    cfg = load_config(CONFIGS_DIR / f"{name}.yaml", need_data=False)
    p = cfg.pair()
    tc = p.collision_time
    assert p.stiff_collision_time == pytest.approx(_stiff_time(p), rel=1e-14)
    assert STIFF_TIMESTEP_FRACTION * p.stiff_collision_time > 0.05 * tc
    assert tc / (STIFF_TIMESTEP_FRACTION * p.stiff_collision_time) == pytest.approx(19.26, abs=0.01)   # README
    per_output = max(1, math.ceil(cfg.output_interval / (p.timestep_fraction * tc)))
    assert time_grid(p, cfg.t_end, cfg.output_interval)[1] == per_output
    schedule = step_schedule(p, cfg.t_end, cfg.output_interval)
    if not schedule.constant:
        assert schedule.per_output_late == max(1, math.ceil(cfg.output_interval / (p.late_timestep_fraction * tc)))


@pytest.mark.parametrize("ratio", [30.0, 100.0, 1000.0])
def test_stiff_contacts_bound_every_step(ratio):
    """A stiffer unloading branch (k2max = ratio k1) shortens tc2 = tc / 6.8, / 12.4, / 39 (e = 0.1): every step,
    early and late, then stays at most tc2/5, and halving the steps halves the bound too."""
    cfg = load_config(CONFIGS_DIR / "pa12_merging.yaml", need_data=False)
    p = cfg.pair().with_values(unloading_ratio=ratio)
    bound = STIFF_TIMESTEP_FRACTION * _stiff_time(p)
    schedule = step_schedule(p, cfg.t_end, cfg.output_interval)
    assert schedule.dt <= bound * (1 + 1e-12) and schedule.dt_late <= bound * (1 + 1e-12)
    assert schedule.dt_late > 0.9 * bound    # the bound, not a smaller step, sets the late step
    halved = step_schedule(p.halved_steps(), cfg.t_end, cfg.output_interval)
    assert halved.dt_late <= 0.5 * bound * (1 + 1e-12)
    if ratio >= 100.0:   # the bound is below tc/50 as well: one step throughout
        assert schedule.constant and schedule.dt <= bound * (1 + 1e-12) < p.timestep_fraction * p.collision_time


def test_a_stiffer_cohesion_branch_bounds_the_step():
    """kc = 40 k1 > k2max = 10 k1: the bound follows the cohesion branch (tc2 = tc / 7.8, e = 0.1)."""
    cfg = load_config(CONFIGS_DIR / "pa12_merging.yaml", need_data=False)
    p = cfg.pair().with_values(cohesion_ratio=40.0)
    assert p.stiff_collision_time == pytest.approx(_stiff_time(p), rel=1e-14)
    assert p.stiff_collision_time < 0.6 * cfg.pair().stiff_collision_time
    schedule = step_schedule(p, cfg.t_end, cfg.output_interval)
    assert schedule.dt_late <= STIFF_TIMESTEP_FRACTION * p.stiff_collision_time * (1 + 1e-12)
