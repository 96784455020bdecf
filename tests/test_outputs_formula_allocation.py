"""The joint allocation of formula outputs (tolalloc.formula_model.allocate_outputs): each
formula linearised, the joint linear allocation checked on the formulas themselves and
re-linearised until every output meets its window, as a single formula's allocation is.
Every expected number here comes from the formulas evaluated in numpy over the bands (a grid
with the corners for the worst case, a Monte Carlo for the statistical criterion) or from
scipy's SLSQP on the formula constraints."""
import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.stats import norm

from tolalloc.allocation import allocate_outputs
from tolalloc.formula_model import ZERO_SLOPE
from tolalloc.pipeline import RunOptions, run_outputs
from tolalloc.project import shared_outputs
from tolalloc.reader import read_workbook

HEADER = ["ID", "Lower", "Upper", "Nominal", "Distribution"]
#: a point (X, Y) at the distance R from the origin: wide bands on a short radius, so that the
#: formulas curve over them
ROWS = [("X", -0.3, 0.3, 0.6, "uniform"), ("Y", -0.3, 0.3, 0.8, "uniform"),
        ("R", -0.2, 0.2, 1.0, "uniform")]
NOMINAL = np.array([r[3] for r in ROWS])
FORMULAS = {"distance": ("SQRT(X^2+Y^2)-R", (-0.2, 0.2)), "area": ("X*Y", (0.38, 0.58))}
FUNCTIONS = {"distance": lambda x, y, r: np.sqrt(x ** 2 + y ** 2) - r,
             "area": lambda x, y, r: x * y}


def workbook(book, rows, formulas, criterion, name="joint.xlsx"):
    settings = [("model", "formula"), ("output_unit", "mm"), ("method", "least-cost"),
                ("criterion", criterion), ("samples", 4000), ("seed", 5)]
    outputs = [["Name", "Lower limit", "Upper limit", "Yield target", "Unit", "Formula"]] + [
        [n, *window, 0.9973, "mm", text] for n, (text, window) in formulas.items()]
    return read_workbook(book(name, settings, [HEADER] + [list(r) for r in rows],
                              {"Outputs": outputs}))


def bands_of(rows, nominal):
    """[(low, high)] of every row: nominal + its allocated deviations."""
    return [(n + r.lower, n + r.upper) for r, n in zip(rows, nominal)]


def brute_range(function, bands, points=21):
    """min and max of ``function`` over a grid of the box (its corners included)."""
    axes = [np.linspace(lo, hi, points) for lo, hi in bands]
    grid = np.meshgrid(*axes, indexing="ij")
    values = function(*grid)
    return float(values.min()), float(values.max())


def once_linearised(project, criterion):
    """The joint allocation of the formulas linearised at the nominal only (what run_outputs
    did before the formulas were re-linearised): the linear joint allocation of their
    gradients."""
    stack, outputs = shared_outputs(project)
    return allocate_outputs(dataclasses.replace(stack, function=None),
                            [dataclasses.replace(o, formula=None) for o in outputs],
                            method="least-cost", criterion=criterion)


def test_worst_case_re_linearised_meets_both_windows_the_nominal_linearisation_misses(book):
    project = workbook(book, ROWS, FORMULAS, "worst-case")
    once = once_linearised(project, "worst-case")
    assert once.status == "optimal"
    before = bands_of(once.rows, NOMINAL)
    # the nominal linearisation's bands, evaluated on the formulas: X*Y is above its tangent
    # plane where X and Y rise together, so the area overshoots its upper limit 0.58
    low, high = brute_range(FUNCTIONS["area"], before)
    assert high > 0.58 + 4e-3
    assert brute_range(FUNCTIONS["distance"], before)[1] > 0.2 + 1e-5

    multi = run_outputs(project, RunOptions(samples=4000))
    allocation = multi.allocation
    assert allocation.status == "optimal"
    after = bands_of(allocation.rows, NOMINAL)
    for output, (name, (_, (lower, upper))) in zip(allocation.outputs, FORMULAS.items()):
        low, high = brute_range(FUNCTIONS[name], after)
        # inside the window (the verification's slack, 1e-9 of the window); the grid's corners
        # are the extremes of these monotone formulas, so the allocation's own worst case,
        # which the run reports, is the brute force's
        assert lower - 1e-9 <= low and high <= upper + 1e-9
        assert (output.worst_case_min, output.worst_case_max) == pytest.approx((low, high),
                                                                              abs=1e-9)
        run_numbers = dict(multi.outputs)[name].allocated_evaluation.worst_case["total"]
        assert run_numbers == pytest.approx((low, high), abs=1e-9)
    # both bind: each formula's extreme within 1e-4 of its window (the narrowing leaves them
    # just inside: the overshoot of the next bands is a little smaller than of the first)
    assert brute_range(FUNCTIONS["distance"], after)[1] > 0.2 - 1e-4
    assert brute_range(FUNCTIONS["area"], after)[1] > 0.58 - 1e-3
    assert "re-linearised 1 time at the new bands' centres" in allocation.message
    assert "aimed at distance [-0.2, 0.1999" in allocation.message
    assert not any("lineari" in w for w in multi.warnings)

    # a second solver: SLSQP on the formulas' worst cases at the corners of the bands, least
    # cost sum 1 / w (reciprocal cost, B = 1 for every row). The true optimum moves X up and Y
    # down (where the area's slopes are smaller), which the linear allocation's placement
    # (closest to the current centres) does not: ours costs no less than that optimum, and
    # less than the best centred allocation (every band symmetric about the nominal)
    n = len(ROWS)
    envelope = [(r[1], r[2]) for r in ROWS]

    def corners(x):
        return np.array(list(itertools.product(*zip(NOMINAL + x[:n], NOMINAL + x[n:])))).T

    constraints = [{"type": "ineq", "fun": lambda x: x[n:] - x[:n] - 1e-6}]
    for name, (_, (lower, upper)) in FORMULAS.items():
        f = FUNCTIONS[name]
        constraints += [{"type": "ineq", "fun": lambda x, f=f, lower=lower: f(*corners(x)) - lower},
                        {"type": "ineq", "fun": lambda x, f=f, upper=upper: upper - f(*corners(x))}]
    start = 0.2 * np.array([e for e, _ in envelope] + [e for _, e in envelope])
    free = minimize(lambda x: float(np.sum(1.0 / (x[n:] - x[:n]))) / 100.0, start,
                    method="SLSQP", bounds=envelope * 2, constraints=constraints,
                    options=dict(ftol=1e-14, maxiter=1000))
    assert free.success, free.message
    centred = minimize(lambda h: float(np.sum(1.0 / (2.0 * h))) / 100.0, 0.2 * start[n:],
                       method="SLSQP", bounds=[(1e-6, e) for _, e in envelope],
                       constraints=[{"type": "ineq", "fun": (lambda h, c=c: c["fun"](
                           np.concatenate([-h, h])))} for c in constraints[1:]],
                       options=dict(ftol=1e-14, maxiter=1000))
    assert centred.success, centred.message
    ours = sum(1.0 / (high - low) for low, high in after)
    assert allocation.cost == pytest.approx(ours, rel=1e-9)
    assert 100.0 * free.fun * (1 - 1e-6) <= ours < 100.0 * centred.fun
    assert ours < 1.02 * 100.0 * free.fun


def test_statistical_re_linearised_meets_both_yield_targets_by_monte_carlo(book):
    project = workbook(book, ROWS, FORMULAS, "statistical")
    multi = run_outputs(project, RunOptions(samples=4000))
    assert multi.allocation.status == "optimal"
    after = bands_of(multi.allocation.rows, NOMINAL)
    # a numpy Monte Carlo of the formulas, every row uniform over its allocated band
    rng = np.random.default_rng(20261224)
    m = 2_000_000
    x, y, r = (rng.uniform(lo, hi, m) for lo, hi in after)
    z = norm.ppf((1 + 0.9973) / 2)  # both limits finite: each tail (1 - p) / 2
    for name, (_, (lower, upper)) in FORMULAS.items():
        values = FUNCTIONS[name](x, y, r)
        inside = np.mean((values >= lower) & (values <= upper))
        # the yield target, with 4 binomial standard errors to spare (uniform inputs have
        # lighter tails than the normal the criterion assumes, so the yield is above it)
        assert inside >= 0.9973 - 4 * math.sqrt(0.9973 * 0.0027 / m)
        # the criterion itself, mean -+ z sigma inside the window: the sample's mean and std
        # against the allocation's second-order mean and first-order sigma, which differ by
        # the formula's higher-order terms (here below 2e-4 of the window) and the sampling
        mean, std = float(values.mean()), float(values.std())
        width = upper - lower
        assert lower - 1e-3 * width <= mean - z * std and mean + z * std <= upper + 1e-3 * width
        own = dict(zip(FORMULAS, multi.allocation.outputs))[name]
        assert own.mean == pytest.approx(mean, abs=2e-4 * width)
        assert own.sigma == pytest.approx(std, rel=2e-3)
        assert own.mean - z * own.sigma >= lower - 1e-9 * width
        assert own.mean + z * own.sigma <= upper + 1e-9 * width
    # the distance's second-order mean sits above its value at the centre (SQRT is convex),
    # which the linearised allocation does not see: its window was narrowed for it
    assert "aimed at distance [-0.2, 0.199" in multi.allocation.message


#: X at a nominal 0 where X^2 has slope 0: the linear allocation cannot see it (the row is kept
#: at its band, +-0.5) and its square reaches 0.25, more than the square's window is wide
KINKED = [("X", -0.5, 0.5, 0.0, "uniform"), ("Y", -0.1, 0.1, 1.0, "uniform"),
          ("Z", -0.1, 0.1, 2.0, "uniform")]
SQUARE = {"square": ("X^2+Y", (0.9, 1.1)), "gap": ("Z-Y", (0.8, 1.2))}


def test_a_formula_that_cannot_be_met_says_which_output_misses_and_by_how_much(book):
    project = workbook(book, KINKED, SQUARE, "worst-case", "kinked.xlsx")
    # the first joint allocation is the one at the nominal's linearisation
    first = bands_of(once_linearised(project, "worst-case").rows, [0.0, 1.0, 2.0])
    low, high = brute_range(lambda x, y, z: x ** 2 + y, first)
    # X^2 + Y over the bands: at least the least Y (X = 0), at most the largest Y + 0.25
    assert (low, high) == pytest.approx((first[1][0], first[1][1] + 0.25), abs=1e-12)
    multi = run_outputs(project, RunOptions(samples=4000))
    allocation = multi.allocation
    assert allocation.status == "infeasible" and allocation.cost is None
    assert allocation.message == (
        "least-cost allocation (worst-case) of the formula outputs cannot be verified: after 1 "
        f"joint linear allocation, square's formula still reaches a true worst case of "
        f"[{low:.6g}, {high:.6g}] mm against its window [0.9, 1.1] ({high - 1.1:.6g} mm above "
        "its upper limit); the window the linear allocation would aim at next is empty for "
        "square (its formula overshoots by more than the window): the formulas curve too much "
        "over these bands for a linear allocation to reach the windows; narrow the envelopes "
        "(or Min width) of the rows with the largest curvature, or widen the windows.")
    # nothing is applied: every row keeps its workbook band, each output is run on them
    assert [(r.lower, r.upper) for r in allocation.rows] == [(r[1], r[2]) for r in KINKED]
    assert [(c.lower, c.upper) for c in multi.stack.contributors] == [(r[1], r[2])
                                                                      for r in KINKED]
    square = allocation.outputs[0]
    assert square.binds and square.upper_margin == pytest.approx(1.1 - high, abs=1e-9)


def test_a_statistical_allocation_the_monte_carlo_of_a_formula_misses_is_said(book):
    # EXP(4 X) of a normal X is lognormal: its upper tail is heavier than the normal the
    # statistical criterion assumes, so mean + z sigma at the upper limit leaves more than
    # (1 - p) / 2 above it
    rows = [("X", -0.3, 0.3, 0.0, "normal"), ("Y", -0.3, 0.3, 1.0, "normal")]
    formulas = {"growth": ("EXP(4*X)", (0.0, 1.5)), "gap": ("Y-X", (0.5, 1.5))}
    multi = run_outputs(workbook(book, rows, formulas, "statistical", "growth.xlsx"),
                        RunOptions(samples=200_000))
    assert multi.allocation.status == "optimal"
    (x_low, x_high), _ = bands_of(multi.allocation.rows, [0.0, 1.0])
    # closed form: X ~ N(centre, (width / 6)^2), 0 <= EXP(4 X) <= 1.5 iff X <= ln(1.5) / 4
    exact = norm.cdf((math.log(1.5) / 4 - 0.5 * (x_low + x_high)) / ((x_high - x_low) / 6))
    assert exact < 0.9973 - 1e-3
    growth = dict(multi.outputs)["growth"].allocated_evaluation.statistical
    assert growth["basis"] == "monte-carlo"
    predicted = growth["predicted_yield"]
    assert predicted == pytest.approx(exact, abs=5 * math.sqrt(exact * (1 - exact) / 200_000))
    assert (f"growth: the bands of the joint allocation meet its yield target by the normal "
            "approximation on its formula (second-order mean -+ z sigma inside the window), but "
            f"give a predicted yield of {100 * predicted:.4f}% ({growth['method']}), below its "
            "yield target 99.7300%: the formula's distribution over the bands is not normal; "
            "allocate with the worst-case criterion, or narrow the envelopes of its rows"
            ) in multi.warnings
    assert not any(w.startswith("gap:") for w in multi.warnings)


def test_the_pin_s_two_gaps_cannot_both_be_met_while_its_offsets_are_kept(tmp_path):
    # samples/pin-in-bore-two-gaps.xlsx allocated by least cost, worst case: the offsets have
    # slope 0 at the nominal (kept at +-0.005 mm each), so the eccentricity reaches
    # e = sqrt(0.01^2 + 0.01^2) = 0.01414 mm; near gap (D - d) / 2 - e >= 0 needs
    # (D - d) / 2 >= 0.01414, far gap (D - d) / 2 + e <= 0.022 needs (D - d) / 2 <= 0.00786:
    # no bands of the bore and pin meet both, and the allocation must say so
    import openpyxl

    from tolalloc.schema import SETTINGS_SHEET

    sample = Path(__file__).resolve().parent.parent / "samples" / "pin-in-bore-two-gaps.xlsx"
    workbook = openpyxl.load_workbook(sample)
    for key, value in workbook[SETTINGS_SHEET].iter_rows(min_row=2, max_col=2):
        if key.value == "method":
            value.value = "least-cost"
        if key.value == "criterion":
            value.value = "worst-case"
    workbook.save(tmp_path / "gaps.xlsx")
    multi = run_outputs(read_workbook(tmp_path / "gaps.xlsx"), RunOptions(samples=4000))
    allocation = multi.allocation
    assert allocation.status == "infeasible" and allocation.criterion == "worst-case"
    assert allocation.message.startswith("Infeasible: with every free row at its minimum width "
                                         "the windows cannot all be met at once")
    assert allocation.message.endswith(
        "after 1 re-linearisation at the new bands' centres, to make room for the formulas' "
        "curvature)")
    kept = {r.id: r.reason for r in allocation.rows}
    assert all(kept[i] == ZERO_SLOPE for i in ("xb", "yb", "xp", "yp"))  # slope 0, not no effect
    assert not any(w.startswith("Each output is judged twice") for w in multi.warnings)


def test_the_iteration_limit_says_which_outputs_still_miss(book, monkeypatch):
    # one joint allocation allowed: the nominal linearisation's bands, whose misses on the
    # formulas (brute force over the bands) the message must give
    from tolalloc import formula_model

    monkeypatch.setattr(formula_model, "ITERATIONS", 1)
    project = workbook(book, ROWS, FORMULAS, "worst-case")
    before = bands_of(once_linearised(project, "worst-case").rows, NOMINAL)
    allocation = run_outputs(project, RunOptions(samples=4000)).allocation
    assert allocation.status == "infeasible"
    (d_low, d_high), (a_low, a_high) = (brute_range(FUNCTIONS[n], before) for n in FORMULAS)
    assert allocation.message == (
        "least-cost allocation (worst-case) of the formula outputs cannot be verified: after 1 "
        f"joint linear allocation, distance's formula still reaches a true worst case of "
        f"[{d_low:.6g}, {d_high:.6g}] mm against its window [-0.2, 0.2] ({d_high - 0.2:.6g} mm "
        f"above its upper limit); area's formula still reaches a true worst case of "
        f"[{a_low:.6g}, {a_high:.6g}] mm against its window [0.38, 0.58] ({a_high - 0.58:.6g} mm "
        "above its upper limit); the limit of 1 joint allocation is reached: the formulas curve "
        "too much over these bands for a linear allocation to reach the windows; narrow the "
        "envelopes (or Min width) of the rows with the largest curvature, or widen the windows.")
    assert [o.binds for o in allocation.outputs] == [True, True]
