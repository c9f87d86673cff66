"""Tests of the analytic neck-growth laws: three-stage law, Frenkel and modified Frenkel, viscosity fits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sinterflow.physics.analytic import (
    FULL_COALESCENCE_NECK_RATIO,
    fit_frenkel_viscosity,
    frenkel_neck_ratio,
    jkr_neck_ratio,
    modified_frenkel_neck_ratio,
    modified_frenkel_time_to,
    three_stage_neck_ratio,
    three_stage_regime,
    three_stage_time_to,
    viscoelastic_neck_ratio,
    viscous_neck_ratio,
    viscous_transition,
)

# PA12 (spec §7, Table 2 and 4): radius [m], C0 [1/Pa], γ [N/m], δc [m]; C1 [1/(Pa s)] chosen so that the
# consistent formulation (spec §3b) reaches a/R = 1 after a few seconds.
PA12 = {"radius": 32.1e-6, "compliance": 2.58e-10, "surface_tension": 0.040,
        "fluidity": 3.0e-5, "separation_distance": 0.28e-6}
SURFACE_TENSION = 0.040


def _stage_parameters(**overrides: float) -> dict:
    return {**PA12, **overrides}


# ----------------------------------------------------------------------------------------------------------
# Three-stage law
# ----------------------------------------------------------------------------------------------------------


def test_jkr_neck_ratio_pa12_by_hand():
    # independent inline computation of eq. (1): a0/R = (9π C0 γ / R)^(1/3)
    by_hand = (9.0 * 3.141592653589793 * 2.58e-10 * 0.040 / 32.1e-6) ** (1.0 / 3.0)
    value = jkr_neck_ratio(32.1e-6, 2.58e-10, 0.040)
    print(f"PA12 a0/R = {value:.6f}")
    assert value == pytest.approx(by_hand, rel=1e-12)
    # 9π · 2.58e-10 · 0.04 / 32.1e-6 = 9.0902e-6, whose cube root is 0.020870
    assert value == pytest.approx(0.020870, rel=1e-4)


def test_stage_laws_follow_the_paper_equations():
    radius, fluidity, separation, gamma = 30e-6, 2e-5, 0.2e-6, 0.035
    t = 0.7
    a1 = viscoelastic_neck_ratio(t, radius, fluidity, separation, gamma)
    a2 = viscous_neck_ratio(t, radius, fluidity, gamma)
    assert a1**7 == pytest.approx(63 * math.pi**3 / 16 * (separation / radius) ** 2
                                  * 2 * fluidity * gamma * t / radius, rel=1e-12)
    assert a2**2 == pytest.approx(8 * fluidity * gamma * t / radius, rel=1e-12)
    assert isinstance(a1, float) and isinstance(a2, float)
    assert viscous_neck_ratio(np.array([0.0, t]), radius, fluidity, gamma).shape == (2,)


def test_viscous_transition_is_the_stage_crossing():
    t_vis, a_vis = viscous_transition(PA12["radius"], PA12["fluidity"], PA12["separation_distance"],
                                      PA12["surface_tension"])
    args = (PA12["radius"], PA12["fluidity"])
    a1 = viscoelastic_neck_ratio(t_vis, *args, PA12["separation_distance"], PA12["surface_tension"])
    a2 = viscous_neck_ratio(t_vis, *args, PA12["surface_tension"])
    assert a1 == pytest.approx(a_vis, rel=1e-10)
    assert a2 == pytest.approx(a_vis, rel=1e-10)
    # eq. (17) as printed in the paper
    assert a_vis == pytest.approx((63 * math.pi**3) ** 0.2
                                  * (PA12["separation_distance"] / (8 * PA12["radius"])) ** 0.4, rel=1e-12)
    # numeric crossing found independently by bisection of ln(a1/a2) in ln t
    low, high = math.log(1e-9), math.log(1e6)
    for _ in range(200):
        mid = 0.5 * (low + high)
        t = math.exp(mid)
        if viscoelastic_neck_ratio(t, *args, PA12["separation_distance"], PA12["surface_tension"]) > \
                viscous_neck_ratio(t, *args, PA12["surface_tension"]):
            low = mid
        else:
            high = mid
    assert math.exp(low) == pytest.approx(t_vis, rel=1e-10)
    # stage 2 dominates just before t_vis, stage 3 just after (a_vis > a0 for PA12)
    assert a_vis > jkr_neck_ratio(PA12["radius"], PA12["compliance"], PA12["surface_tension"])
    regimes = three_stage_regime(np.array([0.5, 0.999, 1.001, 2.0]) * t_vis, **PA12)
    assert regimes.tolist() == [2, 2, 3, 3]


def test_three_stage_continuous_non_decreasing_and_starts_at_jkr():
    a0 = jkr_neck_ratio(PA12["radius"], PA12["compliance"], PA12["surface_tension"])
    t = np.concatenate([[0.0], np.logspace(-12, 3, 20001)])
    neck = three_stage_neck_ratio(t, **PA12)
    assert neck[0] == a0
    assert np.all(np.diff(neck) >= 0.0)
    assert neck.max() == FULL_COALESCENCE_NECK_RATIO
    # continuity at each regime change: the jump across a relative time step ε goes to zero like ε
    t0 = three_stage_time_to(a0 * (1 + 1e-15), **PA12)
    t_vis, _ = viscous_transition(PA12["radius"], PA12["fluidity"], PA12["separation_distance"],
                                  PA12["surface_tension"])
    t_full = three_stage_time_to(FULL_COALESCENCE_NECK_RATIO, **PA12)
    for crossing in (t0, t_vis, t_full):
        for eps in (1e-4, 1e-6, 1e-8):
            before, after = three_stage_neck_ratio(np.array([1 - eps, 1 + eps]) * crossing, **PA12)
            assert 0.0 <= after - before < eps
    regimes = three_stage_regime(t, **PA12)
    assert regimes[0] == 1 and regimes[-1] == 3
    assert set(np.unique(regimes)) == {1, 2, 3}
    assert np.all(np.diff(regimes) >= 0)


def test_three_stage_power_law_exponents():
    t_vis, _ = viscous_transition(PA12["radius"], PA12["fluidity"], PA12["separation_distance"],
                                  PA12["surface_tension"])
    t0 = three_stage_time_to(jkr_neck_ratio(PA12["radius"], PA12["compliance"], PA12["surface_tension"])
                             * (1 + 1e-12), **PA12)
    stage2 = np.array([10 * t0, 0.1 * t_vis])
    stage3 = np.array([10 * t_vis, 100 * t_vis])
    assert three_stage_regime(stage2, **PA12).tolist() == [2, 2]
    assert three_stage_regime(stage3, **PA12).tolist() == [3, 3]
    for times, exponent in ((stage2, 1 / 7), (stage3, 1 / 2)):
        neck = three_stage_neck_ratio(times, **PA12, plateau=None)
        slope = np.diff(np.log(neck))[0] / np.diff(np.log(times))[0]
        assert slope == pytest.approx(exponent, abs=1e-6)


def test_three_stage_plateau_and_no_cap():
    t = np.array([1e3, 1e5])
    assert np.all(three_stage_neck_ratio(t, **PA12) == FULL_COALESCENCE_NECK_RATIO)
    uncapped = three_stage_neck_ratio(t, **PA12, plateau=None)
    assert np.all(uncapped > FULL_COALESCENCE_NECK_RATIO)
    assert three_stage_neck_ratio(1e3, **PA12, plateau=1.1) == 1.1


@pytest.mark.parametrize("parameters", [
    PA12,
    # δc so small that a_vis < a0: stage 2 never dominates, the law jumps from JKR straight to viscous
    _stage_parameters(separation_distance=1e-11),
])
def test_three_stage_time_to_round_trips(parameters):
    a0 = jkr_neck_ratio(parameters["radius"], parameters["compliance"], parameters["surface_tension"])
    assert three_stage_time_to(0.5 * a0, **parameters) == 0.0
    assert three_stage_time_to(a0, **parameters) == 0.0
    assert three_stage_time_to(1.3, **parameters) == math.inf
    assert three_stage_time_to(1.0, **_stage_parameters(fluidity=0.0)) == math.inf
    assert math.isfinite(three_stage_time_to(1.3, **parameters, plateau=None))
    for target in (1.01 * a0, 0.05, 0.2, 0.5, 1.0, FULL_COALESCENCE_NECK_RATIO):
        t = three_stage_time_to(target, **parameters)
        assert 0.0 < t < math.inf
        assert three_stage_neck_ratio(t, **parameters) == pytest.approx(target, rel=1e-12)
        # and it is the FIRST time: just before, the law is below the target
        assert three_stage_neck_ratio(t * (1 - 1e-6), **parameters) < target


def test_regime_scalar_and_tie_at_zero():
    assert three_stage_regime(0.0, **PA12) == 1
    assert isinstance(three_stage_regime(0.0, **PA12), int)
    assert isinstance(three_stage_neck_ratio(1.0, **PA12), float)


# ----------------------------------------------------------------------------------------------------------
# Frenkel and modified Frenkel
# ----------------------------------------------------------------------------------------------------------


def test_frenkel_law():
    radius, viscosity = 30e-6, 93.0
    t = np.array([0.0, 0.01, 0.04])
    expected = np.sqrt(3 * SURFACE_TENSION * t / (2 * viscosity * radius))
    neck = frenkel_neck_ratio(t, radius, SURFACE_TENSION, viscosity)
    np.testing.assert_allclose(neck, expected, rtol=1e-14)


@pytest.mark.parametrize("radius", [30e-6, 60e-6])
@pytest.mark.parametrize("viscosity", [93.0, 3355.0, 23000.0])
def test_modified_frenkel_small_time_limits(radius, viscosity):
    # the published model (the default) is low by (2/3)^(1/2) against Frenkel at early times (module docstring);
    # the rescaled model reduces to Frenkel's law.  Times at which the original law gives a/R = 0.05 and 0.005;
    # the relative O(θ²) correction is ~θ²/3 ≈ 8e-4 at 0.05 and 8e-6 at 0.005.
    for neck, tolerance in ((0.05, 1e-3), (0.005, 1e-5)):
        t = neck**2 * 2 * viscosity * radius / (3 * SURFACE_TENSION)
        frenkel = frenkel_neck_ratio(t, radius, SURFACE_TENSION, viscosity)
        rescaled = modified_frenkel_neck_ratio(t, radius, SURFACE_TENSION, viscosity, form="rescaled")
        published = modified_frenkel_neck_ratio(t, radius, SURFACE_TENSION, viscosity)
        assert rescaled / frenkel == pytest.approx(1.0, abs=tolerance)
        assert published / frenkel == pytest.approx(math.sqrt(2 / 3), abs=tolerance)
        assert published == modified_frenkel_neck_ratio(t, radius, SURFACE_TENSION, viscosity, form="published")


def test_modified_frenkel_long_times_and_shape():
    radius, viscosity = 30e-6, 93.0
    time_scale = radius * viscosity / SURFACE_TENSION  # τ = t / time_scale
    t = time_scale * np.array([5.0, 1.0, 0.0, 30.0, 1e-9, 60.0, 1e4, 1e9, 2.0])  # unsorted on purpose
    neck = modified_frenkel_neck_ratio(t, radius, SURFACE_TENSION, viscosity)
    assert neck.shape == t.shape
    assert neck[2] == 0.0
    order = np.argsort(t)
    assert np.all(np.diff(neck[order]) > -1e-15)
    assert np.all(neck <= FULL_COALESCENCE_NECK_RATIO + 1e-15)
    assert neck[5] == pytest.approx(FULL_COALESCENCE_NECK_RATIO, rel=1e-8)
    assert neck[6] == pytest.approx(FULL_COALESCENCE_NECK_RATIO, rel=1e-14)
    assert neck[3] < FULL_COALESCENCE_NECK_RATIO - 1e-6  # still approaching
    # the order of the times does not change the values
    np.testing.assert_allclose(modified_frenkel_neck_ratio(np.sort(t), radius, SURFACE_TENSION, viscosity),
                               neck[order], rtol=1e-12, atol=0)
    # 2-D input keeps its shape; a scalar gives a float
    assert modified_frenkel_neck_ratio(t.reshape(3, 3), radius, SURFACE_TENSION, viscosity).shape == (3, 3)
    assert isinstance(modified_frenkel_neck_ratio(time_scale, radius, SURFACE_TENSION, viscosity), float)
    # the published form is the rescaled one at 3/2 of the viscosity
    np.testing.assert_allclose(
        modified_frenkel_neck_ratio(t, radius, SURFACE_TENSION, viscosity),
        modified_frenkel_neck_ratio(t, radius, SURFACE_TENSION, 1.5 * viscosity, form="rescaled"), rtol=1e-9)


def test_modified_frenkel_ode_agrees_with_quadrature_inverse():
    radius, viscosity = 60e-6, 3355.0
    # targets below and above the small-angle start (θ = 1e-3) of the integration
    for target in (1e-4, 5e-4, 2e-3, 0.01, 0.3, 0.8, 1.0, 1.2, 1.25):
        t = modified_frenkel_time_to(target, radius, SURFACE_TENSION, viscosity)
        neck = modified_frenkel_neck_ratio(t, radius, SURFACE_TENSION, viscosity)
        assert neck == pytest.approx(target, rel=1e-10)
    full = FULL_COALESCENCE_NECK_RATIO
    assert modified_frenkel_time_to(full, radius, SURFACE_TENSION, viscosity) == math.inf
    assert modified_frenkel_time_to(0.0, radius, SURFACE_TENSION, viscosity) == 0.0


@pytest.mark.parametrize("form, factor", [("published", 1.0), ("rescaled", 1.5)])
def test_modified_frenkel_angle_satisfies_the_rate_equation(form, factor):
    # finite-difference check of dθ/dt = factor (γ/(R0 η)) 2^(-5/3) cos θ sin θ (2 − cos θ)^(1/3)
    #                                      / ((1 − cos θ)(1 + cos θ)^(1/3)), recovering θ from a/R0
    # (factor 1: the published rate of spec §6; 3/2: the rescaled variant)
    radius, viscosity = 30e-6, 93.0
    from scipy.optimize import brentq

    def angle_of(neck: float) -> float:
        def residual(x: float) -> float:
            c = math.cos(x)
            return math.sin(x) * (4 / ((1 + c) ** 2 * (2 - c))) ** (1 / 3) - neck
        return brentq(residual, 0.0, math.pi / 2, xtol=1e-15)

    for t in (1e-3, 1e-2, 5e-2, 1e-1):
        h = 1e-5 * t
        thetas = [angle_of(modified_frenkel_neck_ratio(x, radius, SURFACE_TENSION, viscosity, form))
                  for x in (t - h, t, t + h)]
        numeric_rate = (thetas[2] - thetas[0]) / (2 * h)
        c, s = math.cos(thetas[1]), math.sin(thetas[1])
        rate = (factor * SURFACE_TENSION / (radius * viscosity) * 2 ** (-5 / 3) * c * s * (2 - c) ** (1 / 3)
                / ((1 - c) * (1 + c) ** (1 / 3)))
        assert numeric_rate == pytest.approx(rate, rel=1e-6)


# ----------------------------------------------------------------------------------------------------------
# Viscosity fits
# ----------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["least_squares", "max_overlap"])
@pytest.mark.parametrize("model, form", [("original", "published"), ("modified", "published"),
                                         ("modified", "rescaled")])
@pytest.mark.parametrize("radius", [30e-6, 60e-6])
@pytest.mark.parametrize("viscosity", [93.0, 3355.0, 23000.0])
def test_fit_recovers_viscosity_of_synthetic_curves(viscosity, radius, model, form, method):
    # sample the curve up to the time at which the original law reaches a/R = 1.3
    t_end = 1.3**2 * 2 * viscosity * radius / (3 * SURFACE_TENSION)
    time = np.linspace(0.0, t_end, 40)
    if model == "original":
        neck = frenkel_neck_ratio(time, radius, SURFACE_TENSION, viscosity)
    else:
        neck = modified_frenkel_neck_ratio(time, radius, SURFACE_TENSION, viscosity, form)
    neck[0] = 0.02  # a JKR neck at t = 0 that no Frenkel law has: must be ignored
    fit = fit_frenkel_viscosity(time, neck, radius, SURFACE_TENSION, model=model, method=method, form=form)
    # noise-free data: the 1-D search stops at 1e-10 in ln η, the max-overlap inversion is exact
    assert fit["viscosity"] == pytest.approx(viscosity, rel=1e-6)
    assert fit["rmse"] < 1e-7  # the ODE solution itself is accurate to ~1e-8 in a/R
    assert fit["model"] == model and fit["method"] == method
    assert fit["points_used"] == (39 if method == "least_squares" else 1)


@pytest.mark.parametrize("viscosity", [0.1, 1.0e6, 3.0e7])
def test_fit_finds_the_global_minimum_near_the_search_bounds(viscosity):
    # a curve that saturates at 2^(1/3): the cost is flat over decades of η on both sides of the minimum
    radius = 30e-6
    time = radius * viscosity / SURFACE_TENSION * np.linspace(0.0, 30.0, 40)
    neck = modified_frenkel_neck_ratio(time, radius, SURFACE_TENSION, viscosity)
    fit = fit_frenkel_viscosity(time, neck, radius, SURFACE_TENSION, model="modified")
    assert fit["viscosity"] == pytest.approx(viscosity, rel=1e-6)


def test_fit_defaults_noise_and_wrong_model():
    rng = np.random.default_rng(7)
    radius, viscosity = 32.1e-6, 3355.0
    time = np.linspace(0.1, 5.0, 30)
    clean = modified_frenkel_neck_ratio(time, radius, SURFACE_TENSION, viscosity)
    noisy = clean + rng.normal(0.0, 0.01, time.size)
    fit = fit_frenkel_viscosity(time, noisy, radius, SURFACE_TENSION, model="modified")
    assert fit["method"] == "least_squares"
    assert fit["viscosity"] == pytest.approx(viscosity, rel=0.05)
    assert 0.005 < fit["rmse"] < 0.02
    # the original law cannot follow the plateau: a clearly worse fit
    wrong = fit_frenkel_viscosity(time, clean, radius, SURFACE_TENSION, model="original")
    assert wrong["rmse"] > 0.05


def test_fit_max_overlap_rules():
    radius, viscosity = 30e-6, 93.0
    time = np.array([0.3, 0.1, 0.2, 0.4])  # unsorted; the data reach their maximum twice
    neck = np.array([0.45, 0.3, 0.5, 0.5])
    fit = fit_frenkel_viscosity(time, neck, radius, SURFACE_TENSION, method="max_overlap")
    # the earliest point at the maximum, t = 0.2 s, a/R = 0.5
    assert fit["viscosity"] == pytest.approx(3 * SURFACE_TENSION * 0.2 / (2 * radius * 0.25), rel=1e-12)
    # modified model: points at or near the 2^(1/3) limit are not eligible, the largest one below is used
    t_match = modified_frenkel_time_to(1.1, radius, SURFACE_TENSION, viscosity)
    fit = fit_frenkel_viscosity([t_match, 2 * t_match, 3 * t_match], [1.1, 1.25, 1.26], radius,
                                SURFACE_TENSION, model="modified", method="max_overlap")
    assert fit["viscosity"] == pytest.approx(viscosity, rel=1e-9)
    with pytest.raises(ValueError, match="usable"):
        fit_frenkel_viscosity([1.0, 2.0], [1.25, 1.26], radius, SURFACE_TENSION, model="modified",
                              method="max_overlap")
    with pytest.raises(ValueError, match="t > 0"):
        fit_frenkel_viscosity([0.0], [0.1], radius, SURFACE_TENSION)
    with pytest.raises(ValueError, match="model"):
        fit_frenkel_viscosity([1.0], [0.1], radius, SURFACE_TENSION, model="hopper")
    with pytest.raises(ValueError, match="method"):
        fit_frenkel_viscosity([1.0], [0.1], radius, SURFACE_TENSION, method="best")


def test_neck_ratio_rmse_skips_the_zero_time_points():
    from sinterflow.physics.analytic import neck_ratio_rmse

    data_t, data_y = [0.0, 1.0, 2.0], [0.5, 0.3, 0.6]
    model_t, model_y = [0.0, 2.0], [0.0, 0.4]          # interpolated: 0.2 at t = 1, 0.4 at t = 2
    assert neck_ratio_rmse(data_t, data_y, model_t, model_y) == pytest.approx(math.sqrt((0.01 + 0.04) / 2), rel=1e-12)
    assert neck_ratio_rmse(data_t, data_y, model_t, model_y, skip_zero_time=False) == pytest.approx(
        math.sqrt((0.25 + 0.01 + 0.04) / 3), rel=1e-12)
    with pytest.raises(ValueError, match="t > 0"):
        neck_ratio_rmse([0.0], [0.1], model_t, model_y)


@pytest.mark.parametrize("form", ["published", "rescaled"])
def test_the_fits_dense_modified_frenkel_equals_the_integration_to_the_points(form):
    """The viscosity fit evaluates the modified Frenkel model from one dense solution of its ODE (θ depends on
    k·τ only): within 1e-9 of the integration to the evaluation points, from the small-angle start through
    saturation (measured 5.3e-10 published, 3.0e-11 rescaled: both integrate at rtol 1e-11; the fit's tests ask
    1e-6 of the viscosity)."""
    from sinterflow.physics.analytic import (
        _MODIFIED_FRENKEL_RATE_FACTOR,
        _modified_frenkel_angle,
        _modified_frenkel_angle_dense,
    )

    tau = np.logspace(-8, 3, 3000)
    factor = _MODIFIED_FRENKEL_RATE_FACTOR[form]
    exact = _modified_frenkel_angle(tau, factor)
    dense = _modified_frenkel_angle_dense(tau, factor)
    assert np.max(np.abs(dense - exact) / exact) < 1e-9


def test_reference_rate_cube_root_within_one_ulp():
    """The reference rate's cube root of 1 + cos θ and 2 − cos θ (physics/contact.py, the engine's
    cbrtOneToTwo operation for operation): within 0.83 ulp of the exact root over [1, 2] (README; measured
    0.82 against the long-double cube root over 4 million points), where libm's cbrt is off by up to 2.6 ulp."""
    import decimal
    import random

    from sinterflow.physics.contact import cbrt_one_to_two

    decimal.getcontext().prec = 40
    third = decimal.Decimal(1) / 3
    rng = random.Random(7)
    xs = [1.0, 2.0, 1.5, math.nextafter(1.0, 2.0), math.nextafter(2.0, 1.0)] + [rng.uniform(1.0, 2.0)
                                                                                 for _ in range(20000)]
    worst = 0.0
    for x in xs:
        y = cbrt_one_to_two(x)
        exact = decimal.Decimal(x) ** third
        worst = max(worst, float(abs(decimal.Decimal(y) - exact)) / math.ulp(y))
    assert worst <= 0.83
    assert cbrt_one_to_two(1.0) == 1.0 and cbrt_one_to_two(1.953125) == 1.25   # exact cubes: exact roots


def test_reference_rate_cube_root_is_the_engines_bit_for_bit(tmp_path):
    """physics/contact.py's cube root and the engine's cbrtOneToTwo (normal_model_sintering.h), compiled as the
    engine is (g++ -O2 -fPIC): the same bits on 20,000 points of [1, 2] (README: the same operations in the same
    order), so that an edit of one side alone fails here."""
    import random
    import re
    import subprocess

    from sinterflow.engine.build import MODEL_SOURCES_DIR
    from sinterflow.physics.contact import cbrt_one_to_two

    header = (MODEL_SOURCES_DIR / "normal_model_sintering.h").read_text()
    body = re.search(r"static inline double cbrtOneToTwo\(double x\)\s*(\{.*?\n    \})", header, re.S)
    assert body is not None, "cbrtOneToTwo not found in normal_model_sintering.h"
    source = tmp_path / "cbrt.cpp"
    source.write_text("#include <cstdio>\nstatic double cbrtOneToTwo(double x)\n" + body.group(1) + "\n"
                      "int main() { double x; while (std::scanf(\"%lf\", &x) == 1) std::printf(\"%a\\n\", "
                      "cbrtOneToTwo(x)); }\n")
    subprocess.run(["g++", "-O2", "-fPIC", "-o", str(tmp_path / "cbrt"), str(source)], check=True)
    rng = random.Random(11)
    xs = [1.0, 2.0, 1.953125] + [rng.uniform(1.0, 2.0) for _ in range(20000)]
    out = subprocess.run([str(tmp_path / "cbrt")], input="\n".join(repr(x) for x in xs), capture_output=True,
                         text=True, check=True).stdout.split()
    assert len(out) == len(xs)
    differ = [x for x, c in zip(xs, out) if float.fromhex(c) != cbrt_one_to_two(x)]
    assert not differ, f"{len(differ)} of {len(xs)} differ, first at x = {differ[0]!r}"
