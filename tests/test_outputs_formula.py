"""Several outputs of a formula model (issue 22): one formula per row of the Outputs sheet's
Formula column, each output run as its own single-output formula workbook, the joint yield
every formula evaluated on the same draw of the shared rows."""
import json
import math

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from tolalloc import document as layout
from tolalloc.cli import main
from tolalloc.errors import WorkbookError
from tolalloc.pipeline import RunOptions, run, run_outputs
from tolalloc.project import shared_outputs
from tolalloc.reader import read_workbook
from tolalloc.verdict import judge_joint

HEADER = ["ID", "Lower", "Upper", "Nominal", "Distribution"]
#: a pin P in a bore B, a housing H: the two gaps share the pin
NORMAL = [("B", 0.0, 0.03, 10.0, "normal"), ("P", -0.02, 0.0, 9.98, "normal"),
          ("H", -0.01, 0.01, 10.05, "normal")]
LINEAR = {"bore gap": ("B-P", (0.0, 0.06)), "housing gap": ("H-P", (0.04, 0.1))}
SETTINGS = [("model", "formula"), ("output_unit", "mm"), ("samples", 200_000), ("seed", 7),
            ("method", "none")]


def outputs_book(book, rows, formulas, name="outputs.xlsx", settings=SETTINGS):
    outputs = [["Name", "Lower limit", "Upper limit", "Yield target", "Unit", "Formula"]] + [
        [n, *window, 0.9973, "mm", text] for n, (text, window) in formulas.items()]
    return book(name, list(settings), [HEADER] + [list(r) for r in rows], {"Outputs": outputs})


def test_each_formula_output_is_its_own_single_output_workbook(book):
    project = read_workbook(outputs_book(book, NORMAL, LINEAR))
    assert [s.formula.text.lstrip("=") for s in project.outputs] == ["B-P", "H-P"]
    multi = run_outputs(project, RunOptions(samples=40_000))
    for name, (text, (lower, upper)) in LINEAR.items():
        settings = [s for s in SETTINGS if s[0] != "samples"] + [
            ("samples", 40_000), ("output_formula", text), ("lower_limit", lower),
            ("upper_limit", upper)]
        alone = run(read_workbook(book(f"{name}.xlsx", settings,
                                       [HEADER] + [list(r) for r in NORMAL])))
        ours = dict(multi.outputs)[name]
        assert ours.evaluation.worst_case == alone.evaluation.worst_case
        assert ours.evaluation.rss_sigma == alone.evaluation.rss_sigma
        assert ours.monte_carlo.successes == alone.monte_carlo.successes  # same seed


def test_joint_yield_of_linear_formulas_against_the_multivariate_normal(book):
    multi = run_outputs(read_workbook(outputs_book(book, NORMAL, LINEAR)))
    # rows normal with sigma = width / 6 about the band centre: B ~ N(10.015, 0.005),
    # P ~ N(9.97, 0.02/6), H ~ N(10.05, 0.02/6); bore gap B - P, housing gap H - P share P:
    # mean (0.045, 0.08), covariance [[sB^2 + sP^2, sP^2], [sP^2, sH^2 + sP^2]]
    s_b, s_p, s_h = 0.005, 0.02 / 6, 0.02 / 6
    cov = [[s_b ** 2 + s_p ** 2, s_p ** 2], [s_p ** 2, s_h ** 2 + s_p ** 2]]
    exact = multivariate_normal.cdf([0.06, 0.1], [0.045, 0.08], cov, lower_limit=[0.0, 0.04],
                                    abseps=1e-9, releps=0.0, maxpts=2_000_000)
    assert multi.joint.method == "monte-carlo" and multi.joint_exact is None
    n = multi.joint.samples
    assert abs(multi.joint.yield_ - exact) < 4.0 * math.sqrt(exact * (1 - exact) / n)
    low, high = multi.joint.interval
    assert low <= exact <= high
    assert any("every output's formula evaluated on the same draw" in w for w in multi.warnings)


UNIFORM = [("X", -0.5, 0.5, 3.0, "uniform"), ("Y", -0.5, 0.5, 4.0, "uniform"),
           ("R", -0.2, 0.2, 5.0, "uniform")]
#: nonlinear: the distance of a point from the origin less R, and the product X*Y
NONLINEAR = {"distance": ("SQRT(X^2+Y^2)-R", (-0.3, 0.3)), "area": ("X*Y", (10.5, 13.5))}


def test_joint_yield_of_nonlinear_formulas_against_a_brute_force_monte_carlo(book):
    multi = run_outputs(read_workbook(outputs_book(book, UNIFORM, NONLINEAR)))
    # an independent Monte Carlo in numpy: each row uniform over nominal + [lower, upper]
    rng = np.random.default_rng(12345)
    m = 2_000_000
    x, y, r = (rng.uniform(n + lo, n + hi, m) for _, lo, hi, n, _ in UNIFORM)
    distance, area = np.sqrt(x ** 2 + y ** 2) - r, x * y
    ok_d = (distance >= -0.3) & (distance <= 0.3)
    ok_a = (area >= 10.5) & (area <= 13.5)
    brute = np.mean(ok_d & ok_a)
    n = multi.joint.samples
    # both estimates binomial: their difference has sd sqrt(p(1-p)(1/n + 1/m))
    sd = math.sqrt(brute * (1 - brute) * (1 / n + 1 / m))
    assert 0.2 < brute < 0.95  # the windows bind, so the test can fail
    assert abs(multi.joint.yield_ - brute) < 5.0 * sd
    assert multi.joint.failures["distance"] == pytest.approx(1 - ok_d.mean(), abs=5 * sd)
    assert multi.joint.failures["area"] == pytest.approx(1 - ok_a.mean(), abs=5 * sd)


def test_formula_cells_and_cell_references(book):
    # the Formula column as a typed formula over the Nominal cells, and a reference to a
    # Model sheet cell: the same two outputs as the text formulas over the IDs
    outputs = [["Name", "Lower limit", "Upper limit", "Formula"],
               ["bore gap", 0.0, 0.06, "=Contributors!D2-Contributors!D3"],
               ["housing gap", 0.04, 0.1, "Model!B1"]]
    path = book("cells.xlsx", SETTINGS, [HEADER] + [list(r) for r in NORMAL],
                {"Outputs": outputs, "Model": [["gap", "=Contributors!D4-Contributors!D3"]]})
    cells = run_outputs(read_workbook(path), RunOptions(samples=20_000))
    texts = run_outputs(read_workbook(outputs_book(book, NORMAL, LINEAR)),
                        RunOptions(samples=20_000))
    assert cells.joint.yield_ == texts.joint.yield_
    for name in LINEAR:
        ours, theirs = (dict(run.outputs)[name].evaluation.worst_case["total"]
                        for run in (cells, texts))
        assert ours == pytest.approx(theirs, abs=1e-12)


def test_problems_of_a_formula_outputs_sheet(book):
    formulas = {"bore gap": ("B-P", (0.0, 0.06)), "housing gap": (None, (0.04, 0.1)),
                "bad": ("SQRTT(B)", (0.0, 1.0))}
    with pytest.raises(WorkbookError) as error:
        read_workbook(outputs_book(book, NORMAL, formulas))
    problems = error.value.problems
    assert ("Outputs!F3: the output 'housing gap' has no formula; write its formula over the "
            "contributor IDs (=Bore-Pin) or the cell that holds it (Model!B7)") in problems
    assert any(p.startswith("Outputs!F4") for p in problems)  # the unknown function, at its cell
    with pytest.raises(WorkbookError, match="Settings!B7: this workbook has an Outputs sheet: "
                       "each output's formula is in its Formula column there; remove "
                       "output_formula and output_cell from the Settings"):
        read_workbook(outputs_book(book, NORMAL, LINEAR, "both.xlsx",
                                   SETTINGS + [("output_formula", "B-P")]))
    linear = [("model", "linear")] + SETTINGS[1:]
    rows = [HEADER + ["Sensitivity[bore gap]", "Sensitivity[housing gap]"]] + [
        list(r) + [a, b] for r, a, b in zip(NORMAL, (1, -1, 0), (0, -1, 1))]
    path = book("linear.xlsx", linear, rows, {"Outputs": [
        ["Name", "Lower limit", "Upper limit", "Formula"], ["bore gap", 0.0, 0.06, "B-P"],
        ["housing gap", 0.04, 0.1, None]]})
    with pytest.raises(WorkbookError, match="Outputs!D2: the Formula column is read for the "
                       "formula model, and this workbook's model is linear: clear the cell, or "
                       "set model to formula"):
        read_workbook(path)


def test_joint_allocation_of_linear_formulas_is_the_linear_models(book):
    # B - P and H - P as formulas: their gradients are the linear model's sensitivities, so
    # the joint allocation must give the bands of the same workbook written as a linear stack
    settings = [s for s in SETTINGS if s[0] != "method"] + [("method", "least-cost")]
    formula = run_outputs(read_workbook(outputs_book(book, NORMAL, LINEAR, "f.xlsx", settings)),
                          RunOptions(samples=5000))
    linear = [("model", "linear")] + settings[1:]
    rows = [HEADER + ["Sensitivity[bore gap]", "Sensitivity[housing gap]"]] + [
        list(r) + [a, b] for r, a, b in zip(NORMAL, (1, -1, 0), (0, -1, 1))]
    outputs = [["Name", "Lower limit", "Upper limit"]] + [[n, *w] for n, (_, w) in LINEAR.items()]
    plain = run_outputs(read_workbook(book("l.xlsx", linear, rows, {"Outputs": outputs})),
                        RunOptions(samples=5000))
    assert formula.allocation.status == plain.allocation.status == "optimal"
    for ours, theirs in zip(formula.allocation.rows, plain.allocation.rows):
        assert (ours.lower, ours.upper) == pytest.approx((theirs.lower, theirs.upper), abs=1e-9)
    # linear formulas: the first joint allocation meets both windows on the formulas, nothing
    # is re-linearised, and no warning says the allocation is only linearised
    assert formula.allocation.message.startswith(
        "least-cost allocation (worst-case) of the formula outputs meets all 2 windows: the true "
        "worst case of the allocated bands, evaluated on each formula: bore gap [")
    assert "re-linearised" not in formula.allocation.message
    assert not any("lineari" in w for w in formula.warnings)


def test_joint_allocation_of_nonlinear_formulas_is_judged_on_the_formulas(book):
    settings = [s for s in SETTINGS if s[0] not in ("method", "samples")] + [
        ("method", "least-cost"), ("samples", 5000)]
    multi = run_outputs(read_workbook(outputs_book(book, UNIFORM, NONLINEAR, "n.xlsx", settings)))
    assert multi.allocation.status == "optimal"
    band = {r.id: (n + r.lower, n + r.upper) for r, (_, _, _, n, _) in
            zip(multi.allocation.rows, UNIFORM)}
    # the allocated area X*Y over the allocated bands (X, Y > 0): its extremes at the corners;
    # the distance SQRT(X^2+Y^2) - R: least at the low corner and R high, most at the other
    area = (band["X"][0] * band["Y"][0], band["X"][1] * band["Y"][1])
    distance = (math.hypot(band["X"][0], band["Y"][0]) - band["R"][1],
                math.hypot(band["X"][1], band["Y"][1]) - band["R"][0])
    for name, expected in (("area", area), ("distance", distance)):
        found = dict(multi.outputs)[name].allocated_evaluation.worst_case["total"]
        assert found == pytest.approx(expected, abs=1e-9)
    # re-linearised and verified on the formulas: the distance's true maximum (SQRT(X^2+Y^2)
    # is convex: above its tangent plane) is brought back to its window's edge; the area's
    # stays inside (both checked by hand above)
    assert -0.3 - 1e-9 <= distance[0] < distance[1] <= 0.3 + 1e-9
    assert distance[1] > 0.3 - 1e-6 and 10.5 < area[0] < area[1] < 13.5
    assert "re-linearised 1 time at the new bands' centres" in multi.allocation.message
    assert not any("lineari" in w for w in multi.warnings)


def test_check_and_run_from_the_command_line(book, capsys):
    path = outputs_book(book, NORMAL, LINEAR)
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "OK (formula, 3 contributors" in out
    # each output's own window (the Settings' is open), as the Outputs sheet gives it
    assert "window [-inf, inf]" not in out
    for name, (_, (lower, upper)) in LINEAR.items():
        assert f"  output {name}: window [{lower:g}, {upper:g}] mm\n" in out
    main(["run", str(path), "--no-output", "--json", "--samples", "20000"])
    document = json.loads(capsys.readouterr().out)
    assert layout.problems(document) == []
    assert {row["name"] for row in document["outputs"]["rollup"]} == set(LINEAR)
    assert document["outputs"]["joint"]["method"] == "monte-carlo"
    assert document["outputs"]["joint_exact"] is None


def test_joint_yield_target_of_formula_outputs(book):
    # the exact joint yield of B - P and H - P is 0.99371 (the multivariate normal above):
    # 200,000 samples put the 95 % interval within about +-0.0004 of it, so a target of 99 %
    # passes and one of 99.9 % fails
    for target, status in (("99%", "pass"), ("99.9%", "fail")):
        path = outputs_book(book, NORMAL, LINEAR, f"t{status}.xlsx",
                            SETTINGS + [("joint_yield_target", target)])
        project = read_workbook(path)
        assert not any("joint_yield_target" in w for w in project.warnings)
        assert judge_joint(run_outputs(project)).status == status


def test_sensitivity_columns_of_formula_outputs_are_said_to_be_ignored(book):
    path = book("sens.xlsx", SETTINGS, [HEADER + ["Sensitivity[bore gap]"]] + [
        list(r) + [5.0] for r in NORMAL], {"Outputs": [
            ["Name", "Lower limit", "Upper limit", "Formula"], ["bore gap", 0.0, 0.06, "B-P"],
            ["housing gap", 0.04, 0.1, "H-P"]]})
    project = read_workbook(path)
    assert ("Contributors!F1: the column Sensitivity[bore gap] is ignored: the sensitivities "
            "of the formula output 'bore gap' are its formula's gradient at the nominal; delete "
            "the column") in project.warnings
    # and the gradient is what is used: B - P has sensitivities 1, -1, 0 (not the column's 5)
    _, outputs = shared_outputs(project)
    assert list(outputs[0].sensitivities) == [1.0, -1.0, 0.0]
