"""Rare-event yields (tolalloc.rare): FORM, SORM, importance sampling against closed forms."""
import json
import math

import numpy as np
import pytest
from scipy import integrate, stats
from scipy.special import ndtr

from tolalloc import rare
from tolalloc.errors import InputError
from tolalloc.exact import exact_yield
from tolalloc.stack import Contributor, Stack


def linear(rows, sensitivities):
    return Stack(tuple(rows), np.array(sensitivities, dtype=float), ("total",) * len(rows),
                 ("total",), {}, "mm")


def normal_rows(n):
    """n standard normal rows: band -3..3 read as +-3 sigma (sigma 1, mean 0)."""
    return [Contributor(f"u{i}", -3.0, 3.0, sensitivity=0.0, distribution="normal")
            for i in range(n)]


def function_stack(n, function):
    """A formula-model stack of n standard normal rows whose output is function(X)."""
    return Stack(tuple(normal_rows(n)), np.zeros(n), ("total",) * n, ("total",), {}, "mm",
                 function=function)


def side(stack, name, limit):
    return rare.LimitState(rare.StandardSpace(stack), rare.model_function(stack), name, limit)


def test_form_and_sorm_of_a_linear_normal_stack_are_phi_of_minus_beta():
    # T = x0 + x1 + x2 - 2 x3 (x_i ~ N(0, 1)): sigma_T = sqrt(7); upper limit 5 sqrt(7) is
    # beta = 5 and P = Phi(-5) = 2.8665e-7 (closed form); the design point is
    # x* = beta a / |a| = 5 / sqrt(7) (1, 1, 1, -2); a plane has no curvature, so SORM = FORM
    stack = linear(normal_rows(4), [1.0, 1.0, 1.0, -2.0])
    points = rare.design_points(side(stack, "above", 5 * math.sqrt(7)), np.random.default_rng(1))
    assert len(points) == 1
    point = points[0]
    assert point.beta == pytest.approx(5.0, rel=1e-7)
    assert point.form == pytest.approx(2.8665157e-7, rel=1e-6)
    assert point.breitung == pytest.approx(point.form, rel=1e-4)
    assert point.hohenbichler == pytest.approx(point.form, rel=1e-4)
    expected = 5 / math.sqrt(7) * np.array([1, 1, 1, -2])
    assert [point.values[f"u{i}"] for i in range(4)] == pytest.approx(expected, abs=1e-5)


def test_lower_side_and_nominal_and_sigma():
    # x0 ~ N(10, 0.5^2) (band 8.5..11.5 around nominal 10 is +-3 sigma), x1 ~ N(0, 1):
    # T = 2 x0 + x1, mean 20, sigma sqrt(4 0.25 + 1) = sqrt(2); lower limit 20 - 4 sqrt(2):
    # beta = 4, P = Phi(-4) = 3.1671e-5; x0* = 10 - 4 (2 * 0.5 / sqrt 2) 0.5 = 10 - sqrt 2
    rows = [Contributor("a", -1.5, 1.5, nominal=10.0, sensitivity=2.0, distribution="normal"),
            Contributor("b", -3.0, 3.0, sensitivity=1.0, distribution="normal")]
    stack = linear(rows, [2.0, 1.0])
    point = rare.design_points(side(stack, "below", 20 - 4 * math.sqrt(2)),
                               np.random.default_rng(2))[0]
    assert point.form == pytest.approx(3.16712418e-5, rel=1e-6)
    assert point.values["a"] == pytest.approx(10 - math.sqrt(2), abs=1e-5)
    assert point.values["b"] == pytest.approx(-4 / math.sqrt(2), abs=1e-5)


def test_breitung_on_a_paraboloid_and_importance_sampling_against_quadrature():
    # T = u2 - (kappa / 2)(u0^2 + u1^2), upper limit beta: failure u2 > beta + kappa chi2_2 / 2.
    # Breitung's formula for this paraboloid: Phi(-beta) (1 + beta kappa)^-1 (two curvatures
    # kappa); the exact P = E[Phi(-(beta + kappa C / 2))], C ~ chi2(2), by quadrature
    beta, kappa = 4.0, 0.1
    stack = function_stack(3, lambda x: x[2] - 0.5 * kappa * (x[0] ** 2 + x[1] ** 2))
    limit_state = side(stack, "above", beta)
    points = rare.design_points(limit_state, np.random.default_rng(3))
    point = points[0]
    assert point.beta == pytest.approx(beta, rel=1e-6)
    assert point.curvatures == pytest.approx((kappa, kappa), abs=1e-4)
    assert point.breitung == pytest.approx(ndtr(-beta) / (1 + beta * kappa), rel=1e-3)
    exact = integrate.quad(lambda c: ndtr(-(beta + 0.5 * kappa * c)) * stats.chi2.pdf(c, 2),
                           0, np.inf)[0]
    assert point.hohenbichler == pytest.approx(exact, rel=0.05)  # asymptotic: within 5 %
    estimate = rare.importance_sampling(limit_state, points, np.random.default_rng(4))
    assert estimate.reached and estimate.interval[0] <= exact <= estimate.interval[1]
    assert estimate.relative_half_width <= 0.2


def test_importance_sampling_against_the_exact_convolution_at_1e_6():
    # a linear stack of uniform, triangular and normal rows; the lower limit at the exact
    # convolution's 1e-6 quantile (tolalloc.exact, an independent method: its tails are
    # good to 1e-5 relative at ppm, tests/test_exact.py)
    rows = [Contributor("a", -0.02, 0.02, sensitivity=1.0, distribution="uniform"),
            Contributor("b", -0.03, 0.01, sensitivity=-2.0, distribution="triangular"),
            Contributor("c", -0.01, 0.01, sensitivity=1.5, distribution="normal"),
            Contributor("d", -0.02, 0.02, sensitivity=0.5, distribution="uniform")]
    stack = linear(rows, [1.0, -2.0, 1.5, 0.5])
    lower = float(exact_yield(stack, -1.0, 1.0).quantile([1e-6])[0])
    truth = exact_yield(stack, lower, 1.0).below_lower
    assert truth == pytest.approx(1e-6, rel=0.05)
    limit_state = side(stack, "below", lower)
    points = rare.design_points(limit_state, np.random.default_rng(5))
    estimate = rare.importance_sampling(limit_state, points, np.random.default_rng(6))
    assert estimate.interval[0] <= truth <= estimate.interval[1]
    assert estimate.relative_half_width <= 0.2


def test_irwin_hall_corner_closed_form():
    # ten U(-1, 1): P(S > 8) = P(sum of ten U(0, 1) > 9) = 1 / 10! = 2.7557e-7 (Irwin-Hall);
    # in standard space the failure region is far from a half-space (FORM alone: 2.5e-5)
    stack = linear([Contributor(f"r{i}", -1.0, 1.0, sensitivity=1.0) for i in range(10)],
                   [1.0] * 10)
    limit_state = side(stack, "above", 8.0)
    points = rare.design_points(limit_state, np.random.default_rng(7))
    # the design point: every x_i = 0.8, u_i = Phi^-1(0.9), beta = sqrt(10) Phi^-1(0.9)
    assert points[0].beta == pytest.approx(math.sqrt(10) * stats.norm.ppf(0.9), rel=1e-5)
    estimate = rare.importance_sampling(limit_state, points, np.random.default_rng(8))
    truth = 1 / math.factorial(10)
    assert estimate.interval[0] <= truth <= estimate.interval[1]


def coverage_bounds(seeds, level=0.95, risk=1e-3):
    """The counts of covering intervals consistent with the nominal ``level`` over ``seeds``
    independent seeds: an interval that covers with probability ``level`` covers in
    C ~ Binomial(seeds, level) of them, and lo = binom.ppf(risk / 2), hi = binom.isf(risk / 2)
    give P(C < lo) <= risk / 2 and P(C > hi) <= risk / 2: a correct interval fails this
    with probability at most ``risk``; one too narrow (C low) or too wide (C high) fails."""
    return stats.binom.ppf(risk / 2, seeds, level), stats.binom.isf(risk / 2, seeds, level)


def test_interval_coverage_over_1000_seeds_at_a_normal_1e_6():
    # T = x0 + 2 x1 - x2, x_i ~ N(0, 1): sigma_T = sqrt 6; the upper limit 4.753 sqrt 6 is
    # beta = 4.753 and P = Phi(-4.753) = 1.0021e-6 exactly (closed form). Importance sampling
    # at the (exact) design point, a fresh generator per seed: 1000 independent intervals.
    # coverage_bounds(1000): 926 .. 971 covering (the binomial derivation in its docstring)
    stack = linear(normal_rows(3), [1.0, 2.0, -1.0])
    truth = float(ndtr(-4.753))
    assert truth == pytest.approx(1.0021e-6, rel=1e-4)
    limit_state = side(stack, "above", 4.753 * math.sqrt(6))
    points = rare.design_points(limit_state, np.random.default_rng(9))
    assert points[0].beta == pytest.approx(4.753, rel=1e-7)
    seeds = 1000
    covered = sum(estimate.interval[0] <= truth <= estimate.interval[1]
                  for estimate in (rare.importance_sampling(limit_state, points,
                                                            np.random.default_rng(seed))
                                   for seed in range(seeds)))
    low, high = coverage_bounds(seeds)
    assert (low, high) == (926, 971)
    assert low <= covered <= high, covered


def test_interval_coverage_over_200_seeds_at_1e_6():
    # eight U(-1, 1), P(S > 6.6) = P(sum of eight U(0, 1) > 7.3) = 0.7^8 / 8! = 1.43e-6
    # (Irwin-Hall's corner: (n - s)^n / n! for n - s <= 1); a failure region that is a corner,
    # not a half-space, so the weights are more skewed: coverage_bounds(200) = 179 .. 198
    stack = linear([Contributor(f"r{i}", -1.0, 1.0, sensitivity=1.0) for i in range(8)],
                   [1.0] * 8)
    truth = 0.7 ** 8 / math.factorial(8)
    limit_state = side(stack, "above", 6.6)
    points = rare.design_points(limit_state, np.random.default_rng(9))
    covered = 0
    for seed in range(200):
        estimate = rare.importance_sampling(limit_state, points, np.random.default_rng(seed))
        covered += estimate.interval[0] <= truth <= estimate.interval[1]
    low, high = coverage_bounds(200)
    assert low <= covered <= high, covered


def test_kinked_limit_state_has_two_design_points():
    # T = max(u0, 1.1 u1), upper limit 4.5: two contacts; failure u0 > 4.5 or u1 > 4.5 / 1.1,
    # independent, so P = 1 - (1 - Phi(-4.5)) (1 - Phi(-4.5 / 1.1)) (closed form); design
    # points (4.5, 0) and (0, 4.0909)
    stack = function_stack(2, lambda x: np.maximum(x[0], 1.1 * x[1]))
    limit_state = side(stack, "above", 4.5)
    points = rare.design_points(limit_state, np.random.default_rng(10), starts=8)
    assert sorted(p.beta for p in points) == pytest.approx([4.5 / 1.1, 4.5], rel=1e-5)
    truth = 1 - (1 - ndtr(-4.5)) * (1 - ndtr(-4.5 / 1.1))
    estimate = rare.importance_sampling(limit_state, points, np.random.default_rng(11))
    assert estimate.interval[0] <= truth <= estimate.interval[1]
    # a single design point's importance sampling would miss the second contact's 3.4e-6
    assert truth - ndtr(-4.5 / 1.1) == pytest.approx(ndtr(-4.5), rel=1e-3)


def test_automatic_choice_is_said():
    # linear: the exact convolution; two N(0, 1) rows, limits +-5 sqrt 2: Phi(-5) each side
    stack = linear(normal_rows(2), [1.0, 1.0])
    result = rare.rare_yield(stack, -5 * math.sqrt(2), 5 * math.sqrt(2), np.random.default_rng(0))
    assert result.method == "exact"
    assert result.ppm_below == pytest.approx(1e6 * ndtr(-5), rel=1e-5)
    assert result.ppm_above == pytest.approx(1e6 * ndtr(-5), rel=1e-5)
    # a formula stack at a 1e-2 rate on the upper side: plain Monte Carlo sees ~1000 failures
    # in the pilot; the lower side at Phi(-5): importance sampling
    stack = function_stack(2, lambda x: x[0] + 0.0 * x[1])
    result = rare.rare_yield(stack, -5.0, float(stats.norm.ppf(0.99)), np.random.default_rng(1))
    assert result.above.method == "monte-carlo"
    assert result.below.method == "importance-sampling"
    assert "below: importance sampling" in result.note and "above: plain Monte Carlo" in result.note
    assert result.below.interval[0] <= ndtr(-5) <= result.below.interval[1]
    assert result.above.interval[0] <= 0.01 <= result.above.interval[1]
    # the worst credible unit is on the likelier side: u0 at its limit Phi^-1(0.99); the
    # Monte Carlo side has its FORM point beside, the importance-sampled side its centre
    assert result.design_point["u0"] == pytest.approx(stats.norm.ppf(0.99), abs=1e-4)
    assert result.above.design_points[0].form == pytest.approx(0.01, rel=1e-4)
    assert result.below.design_points[0].values["u0"] == pytest.approx(-5.0, abs=1e-4)
    assert result.interval[0] <= 1 - 0.01 - ndtr(-5) <= result.interval[1]



def test_run_reports_a_rare_yield_section_when_asked():
    # the RV sample's own window: each side fails at about 8e-4; the run's plain Monte Carlo
    # of 4e5 samples (an independent estimate of the same model) must agree with the yield
    # section's per-side intervals (the two intervals overlap)
    from pathlib import Path

    from tolalloc.document import problems as document_check
    from tolalloc.formatting import json_safe
    from tolalloc.intervals import clopper_pearson_interval
    from tolalloc.pipeline import RunOptions, run
    from tolalloc.reader import read_workbook
    from tolalloc.report import to_dict

    project = read_workbook(Path(__file__).resolve().parents[1] / "samples" / "RV-40E-121.xlsx")
    samples = 400_000
    result = run(project, RunOptions(rare_yield=True, samples=samples, seed=5))
    document = to_dict(result)
    section = document["rare_yield"]
    assert document_check(json.loads(json.dumps(json_safe(document)))) == []
    assert set(section) >= {"method", "yield", "interval", "ppm_below", "ppm_above",
                            "design_point", "note", "below", "above", "bands"}
    for name, key in (("below", "below_lower"), ("above", "above_upper")):
        count = round(document["monte_carlo"][key] * samples)
        low, high = clopper_pearson_interval(count, samples)
        side_interval = section[name]["interval"]
        assert side_interval[0] <= high and low <= side_interval[1]
    assert set(section["design_point"]) == set(result.stack.ids)
    assert ("The rare-event yield (rare_yield) is of the assembled total without staggered "
            "assembly or the preload limit; the Monte Carlo models them.") in result.warnings
    assert "rare_yield" not in to_dict(run(project, RunOptions(samples=10_000, seed=5)))


def test_standard_space_is_each_rows_quantile_of_phi_u():
    # x = F^-1(Phi(u)) with F the row's law as the Monte Carlo reads it; expected from
    # scipy.stats' own quantile functions of the same laws (band 0..1 unless said):
    # truncated normal sigma0 = w / 6 cut at the band; Rayleigh whose 99.73 % quantile is
    # the band width; symmetric triangular; normal N(0.5, (1/6)^2); uniform; a measured row's
    # normal fit N(2, 0.1^2) (a quantile table) on nominal 10
    from tolalloc.distributions import QuantileTable

    factor = math.sqrt(-2 * math.log(1 - math.erf(3 / math.sqrt(2))))
    laws = {"truncated-normal": stats.truncnorm(-3, 3, 0.5, 1 / 6),
            "rayleigh": stats.rayleigh(0.0, 1 / factor),
            "triangular": stats.triang(0.5, 0.0, 1.0),
            "normal": stats.norm(0.5, 1 / 6), "uniform": stats.uniform(0.0, 1.0)}
    rows = [Contributor(kind, 0.0, 1.0, distribution=kind) for kind in laws]
    measured = Contributor("measured", -1.0, 1.0, nominal=10.0)
    object.__setattr__(measured, "law", QuantileTable.normal(2.0, 0.1))
    stack = linear(rows + [measured], [1.0] * (len(rows) + 1))
    u = np.array([-5.0, -2.0, -0.3, 0.0, 0.7, 2.5, 5.0])
    x = rare.StandardSpace(stack).values(np.tile(u, (len(rows) + 1, 1)))
    for j, law in enumerate(laws.values()):
        assert x[j] == pytest.approx(law.isf(ndtr(-u)) if j == 1 else law.ppf(ndtr(u)),
                                     rel=1e-9, abs=1e-12)
    assert x[-1] == pytest.approx(10.0 + 2.0 + 0.1 * u, rel=1e-12)


def test_sorm_is_skipped_above_its_row_limit(monkeypatch):
    # the Hessian costs 4 n^2 evaluations: above SORM_MAX_ROWS only FORM is given
    monkeypatch.setattr(rare, "SORM_MAX_ROWS", 3)
    stack = linear(normal_rows(4), [1.0, 1.0, 1.0, 1.0])
    point = rare.design_points(side(stack, "above", 8.0), np.random.default_rng(0))[0]
    assert point.form == pytest.approx(ndtr(-4.0), rel=1e-6)  # beta = 8 / sqrt(4)
    assert point.breitung is None and point.hohenbichler is None and point.curvatures == ()


def test_limits_are_checked():
    stack = function_stack(1, lambda x: x[0])
    with pytest.raises(InputError, match="lower <= upper"):
        rare.rare_yield(stack, 1.0, -1.0, np.random.default_rng(0))


def test_rv_sample_importance_sampling_against_a_plain_monte_carlo_of_1e7_at_1e_4():
    # The RV sample's window tightened to the exact convolution's linearised 1e-4 and 1 - 1e-4
    # quantiles (stage 1's root term moves the true rates a little). Two independent
    # estimates of each side's failure rate of the same model: tolalloc.montecarlo.simulate's
    # plain Monte Carlo of 1e7 samples (its own float32 sampler; about 1000 failures a side,
    # standard error sqrt(p (1 - p) / n), 3 % of p) and importance sampling at the side's
    # design point in the float64 standard space (standard error its half-width / 1.96).
    # Both are near-normal, so z = difference / sqrt(se1^2 + se2^2) is N(0, 1) but for the
    # systematic differences: the sampler's tail cut at 2^-33 per row and its float32
    # rounding (at most 5e-4 of p for 16 uniform rows, the engine's docstring), each under
    # 2 % of one standard error. |z| < 4: a correct pair fails it with probability 6e-5.
    # (benchmarks/bench_rare.py --check runs the same at 1e-5 against 1e9 samples.)
    from pathlib import Path

    from tolalloc.montecarlo import simulate
    from tolalloc.project import build_stack
    from tolalloc.reader import read_workbook

    stack = build_stack(read_workbook(Path(__file__).resolve().parents[1] / "samples"
                                      / "RV-40E-121.xlsx"))
    assert stack.root_rows.size  # not linear: no exact convolution to compare against
    lower, upper = (float(v) for v in exact_yield(stack, -1.0, 1.0).quantile([1e-4, 1 - 1e-4]))
    samples = 10 ** 7
    plain = simulate(stack, lower, upper, samples=samples, rng=2024)
    space, output = rare.StandardSpace(stack), rare.model_function(stack)
    for name, limit, fraction in (("below", lower, plain.below_lower),
                                  ("above", upper, plain.above_upper)):
        assert 5e-5 < fraction < 2e-4  # near the linearised 1e-4
        limit_state = rare.LimitState(space, output, name, limit)
        points = rare.design_points(limit_state, np.random.default_rng(31))
        estimate = rare.importance_sampling(limit_state, points, np.random.default_rng(32),
                                            relative_width=0.1)
        assert estimate.reached
        plain_error = math.sqrt(fraction * (1 - fraction) / samples)
        error = 0.5 * (estimate.interval[1] - estimate.interval[0]) / rare.Z95
        z = (estimate.estimate - fraction) / math.hypot(plain_error, error)
        assert abs(z) < 4, (name, fraction, estimate.estimate, z)


def test_a_sorm_outside_zero_one_is_none():
    # Breitung at beta = 0.5 with two curvatures of -1.5 has a factor 1 - 0.75 ... = 0.25
    # each: Phi(-0.5) / 0.25 = 1.23, not a probability: the asymptotic formula says nothing
    assert rare.probability_or_none(ndtr(-0.5) / 0.25) is None
    assert rare.probability_or_none(0.25) == 0.25
    assert rare.tvedt(0.5, np.array([-1.5, -1.5])) is None   # 1 + 1.5 (-1.5) < 0

    def by_hand(beta, kappa, count):
        """Tvedt's three terms for ``count`` equal curvatures (module docstring)."""
        tail, pdf = ndtr(-beta), math.exp(-beta * beta / 2) / math.sqrt(2 * math.pi)
        at_beta = (1 + beta * kappa) ** (-count / 2)
        at_next = (1 + (beta + 1) * kappa) ** (-count / 2)
        at_complex = ((1 + (beta + 1j) * kappa) ** -0.5) ** count
        return (tail * at_beta + (beta * tail - pdf) * (at_beta - at_next)
                + (beta + 1) * (beta * tail - pdf) * (at_beta - at_complex.real))
    # every factor positive: at kappa = -0.3 (four of them) the sum 0.68 is kept, at -0.4 it
    # is 1.17 and refused
    assert rare.tvedt(0.5, np.full(4, -0.3)) == pytest.approx(by_hand(0.5, -0.3, 4))
    assert 0 < by_hand(0.5, -0.3, 4) < 1 and by_hand(0.5, -0.4, 4) > 1
    assert rare.tvedt(0.5, np.full(4, -0.4)) is None
