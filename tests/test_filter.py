"""Tests of the Bayesian filter: sampling, SMC weights, σ tuning and the spec §5 reference problems."""

import json
import os

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from sinterflow.calibration.sampling import (
    GaussianMixture,
    draw_from_mixture,
    fit_mixture,
    halton,
    to_box,
    to_unit,
    uniform_density,
)
from sinterflow.calibration.smc import (
    effective_sample_size,
    likelihoods,
    log_likelihoods,
    log_posterior,
    posterior,
    summarize,
    tune_sigma,
)

# Spec §5: the linear reference problem.
LINEAR_TRUTH = np.array([0.2, 5.0])
LINEAR_LOWER = [0.001, 0.001]
LINEAR_UPPER = [1.0, 10.0]
LINEAR_LOG = [False, False]
LINEAR_U = np.arange(100.0)


def linear_model(params: np.ndarray) -> np.ndarray:
    """y = a·u + b for every sample row (a, b), shape (N, 100)."""
    return params[:, :1] * LINEAR_U + params[:, 1:]


def run_linear_filter(num_iterations: int, *, seed: int = 0, num_samples: int = 20,
                      sigma_start: float = 1.0) -> list[dict]:
    """The iterative filter on the linear problem, built from the library functions only."""
    observed = linear_model(LINEAR_TRUTH[np.newaxis])[0]
    rng = np.random.default_rng(seed)
    unit = halton(num_samples, 2)
    proposal = uniform_density(num_samples)
    sigma = sigma_start
    history = []
    for _ in range(num_iterations):
        params = to_box(unit, LINEAR_LOWER, LINEAR_UPPER, LINEAR_LOG)
        sigma, weights, ess = tune_sigma(linear_model(params), observed, proposal, ess_target=0.3,
                                         sigma_max=sigma)
        summary = summarize(params, weights[:, -1])
        history.append({"sigma": sigma, "ess": ess, "params": params, "weights": weights, **summary})
        mixture = fit_mixture(unit, weights[:, -1], max_components=1, covariance_type="full",
                              random_state=seed)
        unit, proposal = draw_from_mixture(mixture, num_samples, rng=rng)
    return history


def test_linear_reference_problem_converges_within_one_percent():
    history = run_linear_filter(10, seed=0)
    last = history[-1]
    np.testing.assert_allclose(last["most_probable"], LINEAR_TRUTH, rtol=0.01)
    assert last["sigma"] < 0.01
    sigmas = [entry["sigma"] for entry in history]
    assert all(later <= earlier for earlier, later in zip(sigmas, sigmas[1:], strict=False))
    # The first iteration is the uniform Halton design; the next ones must have improved on it.
    assert np.max(np.abs(history[0]["most_probable"] / LINEAR_TRUTH - 1)) > 0.1


def test_linear_filter_is_bitwise_reproducible():
    first = run_linear_filter(3, seed=7)
    second = run_linear_filter(3, seed=7)
    for a, b in zip(first, second, strict=True):
        assert a["sigma"] == b["sigma"]
        assert np.array_equal(a["params"], b["params"])
        assert np.array_equal(a["weights"], b["weights"])


# Spec §5: posterior and ESS by hand on 3 samples and 4 steps.
HAND_LIKELIHOOD = np.array([
    [1 / 2, 1 / 4, 1 / 3, 1 / 2],
    [1 / 4, 1 / 2, 1 / 3, 1 / 4],
    [1 / 4, 1 / 4, 1 / 3, 1 / 4],
])
HAND_PROPOSAL = np.array([1.0, 0.5, 1.0])


def test_posterior_by_hand():
    # t0: ℓ/q = (1/2, 1/2, 1/4) -> (2, 2, 1)/5
    # t1: (2/5·1/4, 2/5·1/2, 1/5·1/4) = (2, 4, 1)/20 -> (2, 4, 1)/7
    # t2: flat likelihood leaves (2, 4, 1)/7
    # t3: (2/7·1/2, 4/7·1/4, 1/7·1/4) = (4, 4, 1)/28 -> (4, 4, 1)/9
    expected = np.array([
        [2 / 5, 2 / 7, 2 / 7, 4 / 9],
        [2 / 5, 4 / 7, 4 / 7, 4 / 9],
        [1 / 5, 1 / 7, 1 / 7, 1 / 9],
    ])
    weights = posterior(HAND_LIKELIHOOD, HAND_PROPOSAL)
    np.testing.assert_allclose(weights, expected, rtol=1e-13, atol=0)
    np.testing.assert_allclose(np.exp(log_posterior(np.log(HAND_LIKELIHOOD), np.log(HAND_PROPOSAL))),
                               expected, rtol=1e-13, atol=0)


def test_effective_sample_size_by_hand():
    # Σw² = (16 + 16 + 1)/81 = 11/27, so ESS = 1/(3 · 11/27) = 9/11.
    assert effective_sample_size(np.array([4, 4, 1]) / 9) == pytest.approx(9 / 11, rel=1e-14)
    # Σw² = (4 + 16 + 1)/49 = 3/7, so ESS = 7/9.
    assert effective_sample_size(np.array([2, 4, 1]) / 7) == pytest.approx(7 / 9, rel=1e-14)
    assert effective_sample_size(np.full(3, 1 / 3)) == pytest.approx(1.0, rel=1e-14)
    assert effective_sample_size(np.array([0.0, 1.0, 0.0])) == pytest.approx(1 / 3, rel=1e-14)


# Likelihood: observed (2, 4), max y² = 16, residuals chosen so that the exponents are round numbers.
HAND_OBSERVED = np.array([2.0, 4.0])
HAND_SIMULATED = np.array([[2.0, 4.0], [3.0, 4.0], [2.0, 6.0]])


def _normalised(column: list[float]) -> np.ndarray:
    column = np.asarray(column)
    return column / column.sum()


def test_likelihood_by_hand_max_scale():
    # σ = 1/16 and max y² = 16 give Σ_t = 1: exponents -r²/2.
    result = likelihoods(HAND_SIMULATED, HAND_OBSERVED, 1 / 16)
    np.testing.assert_allclose(result[:, 0], _normalised([1, np.exp(-0.5), 1]), rtol=1e-13)
    np.testing.assert_allclose(result[:, 1], _normalised([1, 1, np.exp(-2.0)]), rtol=1e-13)


def test_likelihood_by_hand_step_scale():
    # Σ_0 = σ·2² = 1/4, Σ_1 = σ·4² = 1.
    result = likelihoods(HAND_SIMULATED, HAND_OBSERVED, 1 / 16, scale="step")
    np.testing.assert_allclose(result[:, 0], _normalised([1, np.exp(-2.0), 1]), rtol=1e-13)
    np.testing.assert_allclose(result[:, 1], _normalised([1, 1, np.exp(-2.0)]), rtol=1e-13)


def test_likelihood_inverse_weights_normalised_to_unit_determinant():
    # W = (4, 1) scaled by 1/sqrt(4·1) gives (2, 1/2); Σ = (2, 1/2) at σ = 1/16, max scale.
    result = likelihoods(HAND_SIMULATED, HAND_OBSERVED, 1 / 16, inverse_weights=np.array([4.0, 1.0]))
    np.testing.assert_allclose(result[:, 0], _normalised([1, np.exp(-0.25), 1]), rtol=1e-13)
    np.testing.assert_allclose(result[:, 1], _normalised([1, 1, np.exp(-4.0)]), rtol=1e-13)
    scaled = likelihoods(HAND_SIMULATED, HAND_OBSERVED, 1 / 16, inverse_weights=np.array([40.0, 10.0]))
    np.testing.assert_allclose(scaled, result, rtol=1e-13)


def test_likelihood_columns_sum_to_one():
    rng = np.random.default_rng(3)
    simulated = rng.normal(size=(30, 12))
    observed = rng.normal(size=12)
    for sigma in (1e-3, 0.1, 10.0):
        result = likelihoods(simulated, observed, sigma)
        np.testing.assert_allclose(result.sum(axis=0), np.ones(12), rtol=1e-13)


def test_tiny_sigma_gives_no_nan():
    rng = np.random.default_rng(4)
    simulated = 1.0 + rng.normal(size=(10, 5))
    observed = np.zeros(5) + 1.0
    result = likelihoods(simulated, observed, 1e-8)
    assert np.all(np.isfinite(result))
    np.testing.assert_allclose(result.sum(axis=0), np.ones(5), rtol=1e-13)
    # Each column is a one-hot on the closest sample.
    closest = np.argmin(np.abs(simulated - observed), axis=0)
    np.testing.assert_array_equal(np.argmax(result, axis=0), closest)
    log_lik = log_likelihoods(simulated, observed, 1e-8)
    weights = np.exp(log_posterior(log_lik, np.zeros(10)))
    assert np.all(np.isfinite(weights))
    np.testing.assert_allclose(weights.sum(axis=0), np.ones(5), rtol=1e-13)


def test_halton_equals_scipys_unscrambled_sequence_from_index_1():
    from scipy.stats import qmc

    for dim in (1, 2, 3, 6):
        reference = qmc.Halton(d=dim, scramble=False)
        reference.fast_forward(1)
        np.testing.assert_array_equal(halton(257, dim), reference.random(257))


def test_halton_first_points_are_van_der_corput():
    points = halton(7, 3)
    expected = np.array([
        [1 / 2, 1 / 3, 1 / 5],
        [1 / 4, 2 / 3, 2 / 5],
        [3 / 4, 1 / 9, 3 / 5],
        [1 / 8, 4 / 9, 4 / 5],
        [5 / 8, 7 / 9, 1 / 25],
        [3 / 8, 2 / 9, 6 / 25],
        [7 / 8, 5 / 9, 11 / 25],
    ])
    np.testing.assert_allclose(points, expected, rtol=0, atol=1e-15)
    many = halton(500, 4)
    assert many.shape == (500, 4)
    assert np.all((many > 0) & (many < 1))
    assert len(np.unique(many, axis=0)) == 500


def test_box_mapping_round_trip_with_log_scale():
    lower, upper, log_scale = [0.01, 1e-3], [9.0, 10.0], [False, True]
    unit = np.array([[0.0, 0.0], [0.5, 0.5], [1.0, 1.0], [0.25, 0.75]])
    values = to_box(unit, lower, upper, log_scale)
    np.testing.assert_allclose(values[:, 0], [0.01, 4.505, 9.0, 0.01 + 0.25 * 8.99], rtol=1e-14)
    np.testing.assert_allclose(values[:, 1], [1e-3, 0.1, 10.0, 1.0], rtol=1e-13)
    np.testing.assert_allclose(to_unit(values, lower, upper, log_scale), unit, rtol=0, atol=1e-14)


def test_mixture_dict_round_trip_and_density():
    rng = np.random.default_rng(5)
    samples = np.vstack([rng.normal(0.3, 0.05, size=(15, 2)), rng.normal(0.7, 0.05, size=(15, 2))])
    weights = np.full(30, 1 / 30)
    mixture = fit_mixture(samples, weights, max_components=4, random_state=0)
    restored = GaussianMixture.from_dict(json.loads(json.dumps(mixture.to_dict())))
    assert np.array_equal(restored.weights, mixture.weights)
    assert np.array_equal(restored.means, mixture.means)
    assert np.array_equal(restored.covariances, mixture.covariances)
    assert mixture.weights.sum() == pytest.approx(1.0, abs=1e-14)
    points = rng.uniform(size=(6, 2))
    expected = sum(w * multivariate_normal(m, c).pdf(points)
                   for w, m, c in zip(mixture.weights, mixture.means, mixture.covariances, strict=True))
    np.testing.assert_allclose(restored.pdf_unit(points), expected, rtol=1e-12)


def test_fit_mixture_weights_by_duplication_and_covariance_types():
    samples = np.array([[0.1, 0.2], [0.5, 0.5], [0.9, 0.6], [0.4, 0.8]])
    weights = np.array([0.1, 0.6, 0.2, 0.1])
    copies = np.floor(10 * 4 * weights)
    mixture = fit_mixture(samples, weights, max_components=1, random_state=0)
    assert mixture.means.shape == (1, 2)
    assert mixture.covariances.shape == (1, 2, 2)
    np.testing.assert_allclose(mixture.means[0], np.average(samples, axis=0, weights=copies), rtol=1e-10)
    for covariance_type in ("diag", "spherical", "tied"):
        other = fit_mixture(samples, weights, max_components=2, covariance_type=covariance_type,
                            random_state=0)
        assert other.covariances.shape == (len(other.weights), 2, 2)
        np.linalg.cholesky(other.covariances)


def test_draw_from_mixture_in_box_reproducible_and_truncation_corrected():
    # A component centred on the corner (0, 0): a quarter of its mass lies in the unit box.
    mixture = GaussianMixture(weights=np.array([1.0]), means=np.zeros((1, 2)),
                              covariances=np.array([0.01 * np.eye(2)]))
    first, q_first = draw_from_mixture(mixture, 50, rng=np.random.default_rng(11))
    second, q_second = draw_from_mixture(mixture, 50, rng=np.random.default_rng(11))
    other, _ = draw_from_mixture(mixture, 50, rng=np.random.default_rng(12))
    assert first.shape == (50, 2)
    assert np.all((first >= 0) & (first <= 1))
    assert np.array_equal(first, second) and np.array_equal(q_first, q_second)
    assert not np.array_equal(first, other)
    ratio = q_first / mixture.pdf_unit(first)
    np.testing.assert_allclose(ratio, np.full(50, ratio[0]), rtol=1e-12)
    assert ratio[0] == pytest.approx(4.0, rel=0.05)
    free, q_free = draw_from_mixture(mixture, 200, rng=np.random.default_rng(11), inside_box=False)
    assert np.any(free < 0)
    np.testing.assert_allclose(q_free, mixture.pdf_unit(free), rtol=1e-14)


def test_draw_from_mixture_raises_when_box_unreachable():
    mixture = GaussianMixture(weights=np.array([1.0]), means=np.full((1, 2), 50.0),
                              covariances=np.array([0.01 * np.eye(2)]))
    with pytest.raises(RuntimeError):
        draw_from_mixture(mixture, 10, rng=np.random.default_rng(0), max_tries=5)


def _synthetic_problem() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(21)
    u = np.linspace(0.0, 1.0, 40)
    slopes = rng.uniform(0.5, 1.5, size=50)
    simulated = slopes[:, np.newaxis] * u
    return simulated, u, rng.uniform(0.5, 2.0, size=50)


def test_tune_sigma_hits_ess_target():
    simulated, observed, proposal = _synthetic_problem()
    sigma, weights, ess = tune_sigma(simulated, observed, proposal, ess_target=0.4, sigma_max=1.0)
    assert ess == pytest.approx(0.4, abs=1e-4)
    assert 1e-6 <= sigma <= 1.0
    expected = posterior(likelihoods(simulated, observed, sigma), proposal)
    np.testing.assert_allclose(weights, expected, rtol=1e-10, atol=1e-300)
    assert effective_sample_size(weights[:, -1]) == ess
    again = tune_sigma(simulated, observed, proposal, ess_target=0.4, sigma_max=1.0)
    assert again[0] == sigma and np.array_equal(again[1], weights)


def test_last_step_ess_equals_the_full_recursion():
    """The σ search's O(N) last-step ESS equals the ESS of the full N x T posterior recursion to rounding, with
    and without observation weights, over the σ range the search spans."""
    from sinterflow.calibration.smc import half_misfit, last_step_ess

    simulated, observed, proposal = _synthetic_problem()
    log_q = np.log(proposal)
    for inverse_weights in (None, np.linspace(0.5, 2.0, len(observed))):
        misfit = half_misfit(simulated, observed, inverse_weights)
        for sigma in (1e-6, 1e-4, 3e-3, 0.1, 1.0):
            full = posterior(likelihoods(simulated, observed, sigma, inverse_weights), proposal)[:, -1]
            assert last_step_ess(misfit, log_q, sigma) == pytest.approx(effective_sample_size(full), rel=1e-11)


def test_tune_sigma_keeps_sigma_max_when_target_out_of_reach():
    simulated, observed, proposal = _synthetic_problem()
    sigma, weights, ess = tune_sigma(simulated, observed, proposal, ess_target=0.4, sigma_max=1e-4)
    assert sigma == pytest.approx(1e-4, rel=1e-14)
    assert ess < 0.4
    np.testing.assert_allclose(weights, posterior(likelihoods(simulated, observed, 1e-4), proposal),
                               rtol=1e-10, atol=1e-300)


def test_summarize_by_hand():
    samples = np.array([[1.0, -10.0], [3.0, -20.0], [5.0, -30.0]])
    weights = np.array([0.25, 0.5, 0.25])
    summary = summarize(samples, weights)
    # Variances: 0.25·4 + 0.25·4 = 2 and 0.25·100 + 0.25·100 = 50.
    np.testing.assert_allclose(summary["mean"], [3.0, -20.0], rtol=1e-15)
    np.testing.assert_allclose(summary["std"], [np.sqrt(2.0), np.sqrt(50.0)], rtol=1e-15)
    np.testing.assert_allclose(summary["cv_percent"], [100 * np.sqrt(2.0) / 3, 100 * np.sqrt(50.0) / 20],
                               rtol=1e-15)
    assert summary["most_probable_index"] == 1
    np.testing.assert_array_equal(summary["most_probable"], [3.0, -20.0])


def test_progress_display_terminal_and_log_lines():
    """One updating line on a terminal; plain log lines (final ones always) otherwise."""
    import io

    from sinterflow.calibration.loop import Progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    term = Terminal()
    progress = Progress(stream=term)
    progress.update("iteration 1/3  samples 10/50")
    progress.update("iteration 1/3  samples 50/50  ESS 0.300  sigma 0.1", final=True)
    text = term.getvalue()
    assert text.count("\r\033[K") == 2 and text.endswith("sigma 0.1\n") and text.count("\n") == 1

    log = io.StringIO()
    progress = Progress(stream=log)
    progress.update("iteration 1/3  samples 10/50")
    progress.update("iteration 1/3  samples 20/50")     # within 5 s of the previous line: not repeated
    progress.update("iteration 1/3  samples 50/50  ESS 0.300  sigma 0.1", final=True)
    lines = log.getvalue().splitlines()
    assert lines == ["iteration 1/3  samples 10/50", "iteration 1/3  samples 50/50  ESS 0.300  sigma 0.1"]
    assert "\r" not in log.getvalue()


# ------------------------------------------------------------------ the reported posterior (posterior.py)

from sinterflow.calibration import posterior as post  # noqa: E402


def _noise(errors=(None,), sizes=(2,), labels=None) -> post.NoiseModel:
    slices, start = [], 0
    for n in sizes:
        slices.append(slice(start, start + n))
        start += n
    return post.NoiseModel(tuple(labels or [f"d{j}" for j in range(len(sizes))]), tuple(slices),
                           tuple(None if e is None else np.asarray(e, dtype=float) for e in errors))


def test_jeffreys_and_known_noise_likelihood_by_hand():
    # curve 0 (unknown noise, n = 2): residuals (1, 1) and (2, 0) -> SSR 2 and 4 -> log L = -log 2, -log 4
    # curve 1 (known errors 0.5, 1): residuals (1, 1) and (0, 2) -> -0.5 (4 + 1) and -0.5 (0 + 4)
    observed = np.array([0.0, 0.0, 0.0, 0.0])
    simulated = np.array([[1.0, 1.0, 1.0, 1.0], [2.0, 0.0, 0.0, 2.0]])
    noise = _noise(errors=(None, [0.5, 1.0]), sizes=(2, 2))
    log_lik, ssr = post.log_likelihood(simulated, observed, noise)
    np.testing.assert_allclose(ssr, [[2.0, 2.0], [4.0, 4.0]], rtol=1e-15)
    np.testing.assert_allclose(log_lik, [-np.log(2.0) - 2.5, -np.log(4.0) - 2.0], rtol=1e-14)


def test_pooled_importance_weights_by_hand():
    # iteration 0: 2 uniform samples (q0 = 1); iteration 1: 2 samples from a mixture truncated to the box
    mixture = GaussianMixture(weights=np.array([1.0]), means=np.array([[0.5, 0.5]]),
                              covariances=np.array([0.01 * np.eye(2)]))
    unit = np.array([[0.2, 0.3], [0.8, 0.6], [0.5, 0.5], [0.55, 0.45]])
    proposals = [post.Proposal(num=2), post.Proposal(num=2, mixture=mixture, log_mass=np.log(0.9))]
    q1 = mixture.pdf_unit(unit) / 0.9
    q_bar = 0.5 * 1.0 + 0.5 * q1
    np.testing.assert_allclose(np.exp(post.pooled_log_proposal(unit, proposals)), q_bar, rtol=1e-13)
    log_lik = np.log(np.array([1.0, 2.0, 3.0, 4.0]))
    expected = np.array([1.0, 2.0, 3.0, 4.0]) / q_bar
    np.testing.assert_allclose(post.importance_weights(log_lik, unit, proposals), expected / expected.sum(),
                               rtol=1e-13)
    # a point outside the prior box has no weight, even from an untruncated proposal
    outside = np.vstack([unit, [[1.2, 0.5]]])
    free = [post.Proposal(num=2), post.Proposal(num=3, mixture=mixture, inside_box=False)]
    weights = post.importance_weights(np.zeros(5), outside, free)
    assert weights[-1] == 0.0 and weights.sum() == pytest.approx(1.0, abs=1e-14)
    # Kish ESS: (Σw)²/Σw²
    assert post.kish_ess(np.array([4, 4, 1]) / 9) == pytest.approx(81 / 33, rel=1e-14)


def test_weighted_quantiles_by_hand():
    # equal weights: the weighted CDF at the sorted values is 1/8, 3/8, 5/8, 7/8
    values = np.array([4.0, 1.0, 3.0, 2.0])
    np.testing.assert_allclose(post.weighted_quantiles(values, np.full(4, 0.25), [0.125, 0.5, 0.875]),
                               [1.0, 2.5, 4.0], rtol=1e-15)
    # weights (0.5, 0.5, 0, 0) on (1, 2, 3, 4): the mass sits on 1 and 2 only
    q = post.weighted_quantiles(np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.5, 0.5, 0.0, 0.0]), [0.25, 0.75])
    np.testing.assert_allclose(q, [1.0, 2.0], rtol=1e-15)


def test_search_floor_makes_the_filter_gaussian_the_noise_model():
    """At the floor σ with its inverse weights, the filter's step variances are the noise variances."""
    observed = np.array([0.2, 0.5, 0.9, 1.1, 1.2])
    noise = _noise(errors=(None, [0.02, 0.05]), sizes=(3, 2))
    ssr = np.array([[0.03, 7.0], [0.012, 9.0], [0.05, 1.0]])
    sigma, variances = post.search_noise_floor(ssr, observed, noise)
    np.testing.assert_allclose(variances, [0.004, 0.004, 0.004, 0.0004, 0.0025], rtol=1e-14)
    from sinterflow.calibration.smc import step_variances

    np.testing.assert_allclose(step_variances(observed, sigma, variances), variances, rtol=1e-13)


def _summary(mean_dc, std_dc, ess):
    return {"ess": ess, "coordinates": {"separation_distance": {"mean": mean_dc, "std": std_dc},
                                        "fluidity": {"mean": -4.5, "std": 0.01}}}


def test_convergence_criterion():
    names = ["separation_distance", "fluidity"]
    stable = post.stability(_summary(-7.0, 0.5, 300), _summary(-7.02, 0.51, 420), names, tol=0.05)
    assert stable["converged"] and stable["ess_needed"] == pytest.approx(400)
    moved = post.stability(_summary(-7.0, 0.5, 300), _summary(-7.1, 0.5, 420), names, tol=0.05)
    assert not moved["converged"] and "mean of separation_distance moved by 0.2 std" in moved["reason"]
    few = post.stability(_summary(-7.0, 0.5, 300), _summary(-7.0, 0.5, 399), names, tol=0.05)
    assert not few["converged"] and "ESS 399 < 400" in few["reason"]
    assert not post.stability(None, _summary(-7.0, 0.5, 1e4), names, tol=0.05)["converged"]


def test_identifiability_note_for_a_posterior_that_fills_its_box():
    rng = np.random.default_rng(2)
    unit = np.column_stack([rng.uniform(size=2000), rng.normal(0.5, 0.02, size=2000)])
    values = to_box(unit, [1e-8, 1e-7], [1e-5, 1e-3], [True, True])
    weights = np.full(2000, 1 / 2000)
    summary = post.describe(values, unit, weights, ["separation_distance", "fluidity"], {})
    dc, c1 = summary["parameters"]["separation_distance"], summary["parameters"]["fluidity"]
    assert not dc["identifiability"]["identified"] and "spans 90 % of the prior box" in dc["identifiability"]["note"]
    assert c1["identifiability"]["identified"] and c1["identifiability"]["note"] is None
    assert dc["q05"] < dc["q50"] < dc["q95"]
    assert summary["ess"] == pytest.approx(2000)
    assert abs(summary["correlation"]["separation_distance:fluidity"]["log10"]) < 0.1


# ------------------------------------------------------------------ the real loop on the analytic law

def _synthetic_config(directory, truth: dict, *, noise_std: float, data_seed: int, points: int = 80,
                      errors: bool = False, **calibration):
    """A PA12 config whose one data file holds the analytic law at truth plus Gaussian noise of noise_std."""
    import yaml

    from sinterflow.calibration.forward import AnalyticForwardModel
    from sinterflow.config import load_config
    from sinterflow.paths import CONFIGS_DIR

    directory.mkdir(parents=True, exist_ok=True)
    raw = yaml.safe_load((CONFIGS_DIR / "pa12_virgin.yaml").read_text())
    model = AnalyticForwardModel(load_config(CONFIGS_DIR / "pa12_virgin.yaml"))
    t = np.linspace(0.3, 15.0, points)
    rng = np.random.default_rng(data_seed)
    y = model.curve(t, 32.1e-6, truth["separation_distance"], truth["fluidity"]) + noise_std * rng.standard_normal(
        points)
    data = directory / "synthetic.csv"
    header = "time_s,a_over_R,a_over_R_err\n" if errors else "time_s,a_over_R\n"
    data.write_text("# particle_radius_R_m: 3.21e-5\n" + header + "".join(
        f"{float(a)!r},{max(float(b), 0.0)!r}" + (f",{noise_std!r}" if errors else "") + "\n" for a, b in zip(t, y)))
    raw["t_end"] = 15.0
    raw["calibration"]["data"] = [{"file": str(data), "radius": 32.1e-6}]
    raw["calibration"].update(calibration)
    path = directory / "config.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return load_config(path)


def _scratch(tmp_path):
    """A memory-backed scratch directory when there is one: the loop fsyncs every sample file."""
    import tempfile
    from pathlib import Path

    shm = Path("/dev/shm")
    if shm.is_dir() and os.access(shm, os.W_OK):
        return Path(tempfile.mkdtemp(prefix="sinterflow-test-", dir=shm))
    return tmp_path


def _calibrate_analytic(cfg, out, **kwargs):
    from sinterflow.calibration.forward import AnalyticForwardModel
    from sinterflow.calibration.loop import Calibration, Progress

    return Calibration(cfg, out, forward_model=AnalyticForwardModel(cfg), plots=False,
                       progress=kwargs.pop("progress", Progress(enabled=False)), **kwargs).run()


TRUTH = {"separation_distance": 1.5e-6, "fluidity": 1.0e-5}


@pytest.mark.slow
def test_credible_intervals_cover_the_truth(tmp_path):
    """30 synthetic data sets, noise std 0.02: the 90 % intervals hold the truth in 75-100 % of them.

    (An exact grid posterior of the same data sets holds it in 27 of 30 for each; over 200 seeds in 88 and 90 %.)
    """
    import shutil

    scratch = _scratch(tmp_path)
    inside = {name: 0 for name in TRUTH}
    count = 30
    try:
        for seed in range(count):
            cfg = _synthetic_config(scratch / f"set{seed}", TRUTH, noise_std=0.02, data_seed=seed, num_samples=30,
                                    tol=0.1, max_iterations=30, seed=seed)
            result = _calibrate_analytic(cfg, scratch / f"out{seed}")
            assert result["converged"], result["stopped_by"]
            for name, value in TRUTH.items():
                p = result["parameters"][name]
                inside[name] += p["q05"] <= value <= p["q95"]
            (noise,) = result["noise"].values()
            assert noise["kind"] == "unknown (marginalised)"
            assert abs(noise["std"] / 0.02 - 1) < 0.3, (seed, noise)
            shutil.rmtree(scratch / f"out{seed}")
    finally:
        if scratch != tmp_path:
            shutil.rmtree(scratch, ignore_errors=True)
    for name, hits in inside.items():
        assert 0.75 * count <= hits <= count, (name, hits)


def test_too_short_run_reports_not_converged_and_warns(tmp_path):
    """Two iterations cannot meet the criterion: converged false, the reason, a warning with the next step."""
    import io

    from sinterflow.calibration.loop import Progress

    cfg = _synthetic_config(tmp_path / "data", TRUTH, noise_std=0.02, data_seed=0, num_samples=20, tol=0.1,
                            max_iterations=2)
    stream = io.StringIO()
    result = _calibrate_analytic(cfg, tmp_path / "out", progress=Progress(stream=stream, enabled=False))
    assert result["converged"] is False
    assert result["stopped_by"]["criterion"] == "max_iterations"
    assert "ESS" in result["convergence"]["reason"]
    assert "--max-iterations" in result["next_step"]
    text = stream.getvalue()
    assert "did NOT converge" in text and "Next step" in text
    saved = json.loads((tmp_path / "out" / "calibration.json").read_text())
    assert saved["converged"] is False and saved["next_step"] == result["next_step"]
    for name in TRUTH:
        assert {"mean", "std", "q05", "q50", "q95", "identifiability"} <= set(saved["parameters"][name])
    assert set(saved["correlation"]) == {"separation_distance:fluidity"}
    assert saved["posterior"]["ess"] >= 1
    assert saved["search"]["final_sigma"] > 0
    lines = (tmp_path / "out" / "prediction.csv").read_text().splitlines()
    assert lines[4].split(",") == ["time_s", "a_over_R", "credible_q05", "credible_q50", "credible_q95",
                                   "predictive_q05", "predictive_q50", "predictive_q95"]
    rows = np.array([[float(x) for x in ln.split(",")] for ln in lines[5:]])
    assert np.all(rows[:, 5] <= rows[:, 2] + 1e-12) and np.all(rows[:, 4] <= rows[:, 7] + 1e-12)


def test_error_column_gives_a_known_noise_model(tmp_path):
    """a_over_R_err in the data file: the likelihood uses it, and the reported noise is that error."""
    cfg = _synthetic_config(tmp_path / "data", TRUTH, noise_std=0.02, data_seed=3, errors=True, num_samples=20,
                            tol=0.1, max_iterations=3)
    assert cfg.calibration.data[0].neck_ratio_err == (0.02,) * 80
    result = _calibrate_analytic(cfg, tmp_path / "out")
    (noise,) = result["noise"].values()
    assert noise == {"kind": "known", "std": pytest.approx(0.02, rel=1e-12), "unit": "1 (a/R)"}
    assert result["noise_model"]["per_dataset"][0]["kind"] == "known"


def test_error_column_must_be_positive(tmp_path):
    from sinterflow.config import read_curve
    from sinterflow.errors import ConfigError

    path = tmp_path / "bad.csv"
    path.write_text("# particle_radius_R_m: 3e-5\ntime_s,a_over_R,a_over_R_err\n0.5,0.3,0.01\n1.0,0.4,0\n")
    with pytest.raises(ConfigError) as info:
        read_curve(path)
    text = str(info.value)
    assert "a_over_R_err" in text and "line 4" in text and "not positive" in text


@pytest.mark.parametrize("content", ["", "{\"parameters\": {", "[1, 2]"])
def test_predict_refuses_an_empty_or_corrupt_calibration(tmp_path, run_cli, content):
    """`sinterflow predict` on a broken calibration.json: the one-paragraph error, before any engine run."""
    from .conftest import EXP91D

    cal = tmp_path / "cal"
    cal.mkdir()
    (cal / "calibration.json").write_text(content)
    result = run_cli("predict", cal, EXP91D, "--output", tmp_path / "out")
    assert result.returncode != 0
    assert "calibration.json" in result.stderr and "Fix:" in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_mixture_fit_on_one_thread_equals_scikit_learns_default_threads():
    """fit_mixture limits scikit-learn to one thread (speed on a busy machine); the mixture is the same bit for
    bit as the estimator's fit with its default threads."""
    from sklearn.mixture import BayesianGaussianMixture

    from sinterflow.calibration.sampling import fit_mixture

    rng = np.random.default_rng(7)
    unit = rng.random((300, 2))
    weights = np.exp(-((unit - [0.4, 0.6]) ** 2).sum(axis=1) / 0.02)
    weights /= weights.sum()
    for components in (1, 3):
        ours = fit_mixture(unit, weights, max_components=components, covariance_type="full", random_state=5)
        training = np.repeat(unit, np.floor(10.0 * len(weights) * weights).astype(int), axis=0)
        theirs = BayesianGaussianMixture(n_components=components, covariance_type="full",
                                         weight_concentration_prior_type="dirichlet_process", max_iter=1000,
                                         n_init=1, reg_covar=1e-6, random_state=5).fit(training)
        keep = theirs.weights_ >= 1e-12
        np.testing.assert_array_equal(ours.means, theirs.means_[keep])
        np.testing.assert_array_equal(ours.weights, theirs.weights_[keep] / theirs.weights_[keep].sum())


def test_launches_get_samples_dealt_back_and_forth_in_cost_order():
    """Samples sorted by fluidity (slowest first) are dealt 1 2 2 1 1 2 ...: each launch of an iteration gets a
    like share of slow and fast pairs (the slow and fast halves cut apart cost 4.5e6 against 1.4e6 pair-steps)."""
    from sinterflow.calibration.loop import deal_in_turn

    assert deal_in_turn(list(range(10)), 2) == [[0, 3, 4, 7, 8], [1, 2, 5, 6, 9]]
    assert deal_in_turn(list(range(7)), 3) == [[0, 5, 6], [1, 4], [2, 3]]
    chunks = deal_in_turn(list(range(50)), 2)
    assert sorted(sum(chunks, [])) == list(range(50)) and [len(c) for c in chunks] == [25, 25]
    # costs falling with rank: the two launches' sums within one rank's cost of each other
    cost = 1.0 / (1.0 + np.arange(50))
    sums = [sum(cost[i] for i in c) for c in chunks]
    assert abs(sums[0] - sums[1]) <= cost[0]


def test_a_failing_final_phase_stops_and_reaps_its_drawing_child(tmp_path):
    """The evolution figure is drawn in a forked child from the start of the final phase; when that phase then
    fails (here the prediction run), the child is stopped and reaped, no partial figure or calibration.json is
    left, and the error reaches the caller."""
    from sinterflow.calibration.forward import AnalyticForwardModel
    from sinterflow.calibration.loop import Calibration, Progress

    cfg = _synthetic_config(tmp_path / "data", TRUTH, noise_std=0.02, data_seed=0, num_samples=20, tol=0.1,
                            max_iterations=2)
    model = AnalyticForwardModel(cfg)

    class FailingPrediction:
        hash, to_dict = model.hash, model.to_dict

        def __call__(self, parameters, *args):
            if len(parameters) == 1:                 # the final phase's posterior-mean run
                raise RuntimeError("prediction failed")
            return model(parameters, *args)

    started = []
    calibration = Calibration(cfg, tmp_path / "out", forward_model=FailingPrediction(), plots=True,
                              progress=Progress(enabled=False))
    original = calibration._start_figures
    calibration._start_figures = lambda group: started.extend(original(group)) or started
    with pytest.raises(RuntimeError, match="prediction failed"):
        calibration.run()
    assert started, "the evolution figure was not forked"
    for pid, _ in started:
        with pytest.raises(ChildProcessError):
            os.waitpid(pid, os.WNOHANG)
    out = tmp_path / "out"
    assert not (out / "calibration.json").exists()
    assert not list(out.glob(".*.tmp")), list(out.glob(".*.tmp"))


def test_one_component_fit_equals_scikit_learns_bit_for_bit_without_importing_it():
    """A one-component fit (every shipped calibration: max_components 1) is computed in closed form: equal bit for
    bit to scikit-learn's BayesianGaussianMixture on weighted samples of 1-3 dimensions, including duplicated and
    identical rows, and fit_mixture then does not import scikit-learn (about 2 s of CPU in every calibration)."""
    import subprocess
    import sys
    import warnings

    from sklearn.mixture import BayesianGaussianMixture

    from sinterflow.calibration.sampling import _positive_definite, fit_mixture

    rng = np.random.default_rng(11)
    cases = [(np.repeat([[0.3, 0.7]], 5, axis=0), np.full(5, 0.2)),
             (np.array([[0.1, 0.2], [0.1, 0.2], [0.5, 0.9]]), np.array([0.25, 0.25, 0.5]))]
    for _ in range(60):
        n, d = int(rng.integers(3, 60)), int(rng.integers(1, 4))
        weights = rng.random(n) ** rng.integers(1, 8)
        cases.append((rng.random((n, d)) * rng.random(), weights / weights.sum()))
    fitted = 0
    for unit, weights in cases:
        training = np.repeat(unit, np.floor(10.0 * len(weights) * weights).astype(int), axis=0)
        if len(training) < 2:
            continue
        ours = fit_mixture(unit, weights, max_components=1, covariance_type="full", random_state=3)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            theirs = BayesianGaussianMixture(n_components=1, covariance_type="full",
                                             weight_concentration_prior_type="dirichlet_process", max_iter=1000,
                                             n_init=1, reg_covar=1e-6, random_state=3).fit(training)
        np.testing.assert_array_equal(ours.means, theirs.means_)
        np.testing.assert_array_equal(ours.covariances, _positive_definite(theirs.covariances_))
        np.testing.assert_array_equal(ours.weights, [1.0])
        fitted += 1
    assert fitted >= 50
    code = ("import sys, numpy as np; from sinterflow.calibration.sampling import fit_mixture; "
            "fit_mixture(np.random.default_rng(0).random((50, 2)), np.full(50, 0.02), max_components=1, "
            "random_state=0); print('sklearn' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() \
        == "False"


def test_logsumexp_equals_scipys_bit_for_bit():
    """sampling.logsumexp (written out: scipy.special's import costs about 0.5 s of CPU per calibration) gives
    scipy's values bit for bit, shapes and types included: ties of the largest term, -inf terms, columns all -inf,
    +inf and nan, along either axis and over all elements."""
    from scipy.special import logsumexp as scipy_logsumexp

    from sinterflow.calibration.sampling import logsumexp

    rng = np.random.default_rng(2)
    for trial in range(400):
        shape = (int(rng.integers(1, 6)), int(rng.integers(1, 60)))
        a = rng.normal(size=shape) * 10 ** rng.uniform(-2, 4)
        if trial % 3 == 0:
            a[rng.random(shape) < 0.3] = -np.inf
        if trial % 7 == 0:
            a[rng.random(shape) < 0.05] = np.inf
        if trial % 11 == 0:
            a[rng.random(shape) < 0.05] = np.nan
        if trial % 5 == 0:
            a[:, 0] = np.max(a)
        if trial % 13 == 0:
            a[:] = -np.inf
        for axis in (0, 1, None):
            with np.errstate(all="ignore"):
                theirs = scipy_logsumexp(a, axis=axis)
            ours = logsumexp(a, axis=axis)
            assert type(ours) is type(theirs) and np.shape(ours) == np.shape(theirs)
            np.testing.assert_array_equal(ours, theirs)
    for empty, axis in ((np.zeros(0), None), (np.zeros((0, 3)), 0), (np.zeros((2, 0)), 1), (np.zeros((0, 3)), 1)):
        ours, theirs = logsumexp(empty, axis=axis), scipy_logsumexp(empty, axis=axis)
        assert type(ours) is type(theirs) and np.shape(ours) == np.shape(theirs)
        np.testing.assert_array_equal(ours, theirs)


def test_bounded_minimum_takes_scipys_points():
    """smc.bounded_minimum (Brent's method, written out: scipy.optimize's import costs about 0.75 s of CPU per
    calibration) returns the same x and f(x) as scipy.optimize.minimize_scalar(method="bounded") with the same
    xatol, for smooth, flat-topped, kinked and periodic functions (the σ search's (ESS − target)² among them)."""
    import functools
    import math

    from scipy.optimize import minimize_scalar

    from sinterflow.calibration.smc import bounded_minimum

    rng = np.random.default_rng(3)
    shapes = [lambda x, c, w: ((x - c) / w) ** 2, lambda x, c, w: (math.tanh((x - c) / w) - 0.3) ** 2,
              lambda x, c, w: math.cos((x - c) / w) + 0.1 * x, lambda x, c, w: abs(x - c),
              lambda x, c, w: (1.0 / (1.0 + math.exp(-(x - c) / w)) - 0.5) ** 2]
    for trial in range(600):
        c, w = rng.uniform(-3, 3), 10 ** rng.uniform(-3, 1)
        low = c - rng.uniform(0, 2) * 3 * w
        high = low + rng.uniform(0.01, 6) * w
        xatol = 10 ** rng.uniform(-10, -4)
        func = functools.partial(shapes[trial % len(shapes)], c=c, w=w)
        theirs = minimize_scalar(func, bounds=(low, high), method="bounded", options={"xatol": xatol})
        assert bounded_minimum(func, low, high, xatol=xatol) == (theirs.x, theirs.fun)


def test_sampling_efficiency_caveat_below_the_floor():
    """The posterior ESS gained per sample over the last 5 iterations: 0.26 (PS 30 µm reference with one
    component, 0.17 std off an exact grid) gives the caveat naming calibration.max_components; 0.8 (the shipped
    calibrations: 0.74-0.94) gives none; a run of 5 iterations or fewer is not judged."""
    from sinterflow.calibration.loop import SAMPLING_EFFICIENCY_FLOOR, sampling_efficiency

    def run(gains, first=5.0):
        ess, out = first, [{"num_samples": 50, "posterior": {"ess": first}}]
        for g in gains:
            ess += 50 * g
            out.append({"num_samples": 50, "posterior": {"ess": ess}})
        return out

    poor = sampling_efficiency(run([0.9, 0.3, 0.28, 0.2, 0.23, 0.3]), 1, "reference")
    assert poor["gain_per_sample"] == pytest.approx((0.3 + 0.28 + 0.2 + 0.23 + 0.3) / 5)
    assert poor["gain_per_sample"] < SAMPLING_EFFICIENCY_FLOOR
    assert "calibration.max_components: {reference: 2}" in poor["caveat"] and "1 Gaussian component)" in poor["caveat"]
    good = sampling_efficiency(run([0.3, 0.9, 0.8, 0.85, 0.7, 0.75]), 2, "consistent")
    assert good["gain_per_sample"] == pytest.approx(0.8) and good["caveat"] is None
    short = sampling_efficiency(run([0.1, 0.1, 0.1, 0.1]), 1, "consistent")
    assert short["gain_per_sample"] is None and short["caveat"] is None
