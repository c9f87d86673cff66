"""Tests of the Bayesian filter: sampling, SMC weights, σ tuning and the spec §5 reference problems."""

import json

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
