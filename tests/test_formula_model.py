"""The formula model end to end: workbook -> compiled formula -> true statistics, Monte Carlo
of the formula, allocation verified on it."""
from __future__ import annotations

import json
import math

import openpyxl
import pytest

from tolalloc import formula_example
from tolalloc.cli import main
from tolalloc.errors import WorkbookError
from tolalloc.pipeline import RunOptions, run
from tolalloc.reader import read_workbook


def _book(path, settings, rows):
    wb = openpyxl.Workbook()
    ws = wb.active
    ws.title = "Settings"
    ws.append(["Key", "Value"])
    for row in settings:
        ws.append(list(row))
    ws = wb.create_sheet("Contributors")
    for row in rows:
        ws.append(list(row))
    for sheet in wb.worksheets:  # the formula text is text in a Value cell
        for line in sheet.iter_rows():
            for cell in line:
                if isinstance(cell.value, str) and cell.value.startswith("="):
                    cell.data_type = "s"
    wb.save(path)
    return path


ROWS = [["ID", "Nominal", "Lower", "Upper", "Distribution"], ["A", 10.0, -0.1, 0.1, "normal"],
        ["B", 4.0, -0.05, 0.05, "uniform"], ["C", 2.5, -0.02, 0.03, "triangular"]]


def test_a_linear_formula_gives_the_linear_models_numbers(tmp_path):
    formula = _book(tmp_path / "f.xlsx", [("model", "formula"), ("output_formula", "=A-2*B+0.5*C"),
                                           ("lower_limit", 1.5), ("upper_limit", 3.0),
                                           ("samples", 50000), ("seed", 3)], ROWS)
    rows = [r + ["Sensitivity"] if j == 0 else r + [s] for j, (r, s) in
            enumerate(zip(ROWS, [None, 1, -2, 0.5]))]
    linear = _book(tmp_path / "l.xlsx", [("model", "linear"), ("lower_limit", 1.5),
                                          ("upper_limit", 3.0), ("samples", 50000),
                                          ("seed", 3)], rows)
    f = run(read_workbook(formula), RunOptions())
    lin = run(read_workbook(linear), RunOptions())
    assert f.evaluation.nominal["total"] == pytest.approx(lin.evaluation.nominal["total"], abs=1e-12)
    for a, b in zip(f.evaluation.worst_case["total"], lin.evaluation.worst_case["total"]):
        assert a == pytest.approx(b, abs=1e-12)
    assert f.evaluation.rss_sigma == pytest.approx(lin.evaluation.rss_sigma, rel=1e-9)
    assert f.evaluation.mean["total"] == pytest.approx(lin.evaluation.mean["total"], abs=1e-12)
    # linear over the bands: the first-order statistics stand (tolalloc.formula_model.simulated)
    assert f.evaluation.statistical["basis"] == "first-order"
    assert f.evaluation.statistical["nonlinearity"] == []
    # the Monte Carlo of the formula and of the linear stack see the same samples
    assert f.monte_carlo.successes == lin.monte_carlo.successes
    assert f.monte_carlo.mean == pytest.approx(lin.monte_carlo.mean, rel=1e-6)


def test_the_worked_example_reports_the_true_worst_case(tmp_path, capsys):
    path = tmp_path / "pin.xlsx"
    formula_example.write_workbook(path)
    assert main(["run", str(path), "--json", "--no-output", "--samples", "20000"]) == 0
    document = json.loads(capsys.readouterr().out)
    # closed form (tolalloc.formula_example): the smallest clearance is the smallest diameter
    # difference (0 + 0.007) / 2 minus the largest offset sqrt(2) * 2 * 0.005
    assert document["worst_case"]["min"] == pytest.approx(0.0035 - math.sqrt(2) * 0.01, abs=1e-9)
    # the largest: the largest diameter difference (0.021 + 0.020) / 2 at zero offset
    assert document["worst_case"]["max"] == pytest.approx(0.0205, abs=1e-9)
    linearised = document["nonlinear"]["worst_case"]
    assert linearised["linear_min"] == pytest.approx(0.0035, abs=1e-9)  # offsets slope 0
    assert document["formula"]["where"] == "Model!B7"
    assert document["nominal"]["total"] == pytest.approx(0.0, abs=1e-12)


def test_allocation_is_verified_on_the_formula(tmp_path):
    path = tmp_path / "pin.xlsx"
    formula_example.write_workbook(path)
    wb = openpyxl.load_workbook(path)
    wb["Settings"].append(["method", "least-cost"])
    contributors = wb["Contributors"]
    contributors["H1"], contributors["I1"] = "Envelope lower", "Envelope upper"
    for r in range(2, 8):
        contributors.cell(r, 8).value = contributors.cell(r, 4).value - 0.01
        contributors.cell(r, 9).value = contributors.cell(r, 5).value + 0.01
    wb.save(path)
    result = run(read_workbook(path), RunOptions(samples=20000, seed=1))
    assert result.allocation.status == "optimal"
    low, high = result.allocated_evaluation.worst_case["total"]
    # the linearised allocation alone would aim at the window; the formula's offsets take
    # sqrt(2) * 0.01 of it (see the worked example), so the verified bands end inside it
    assert low >= -1e-9 and high <= 0.02 + 1e-9
    assert "evaluated on the formula" in result.allocation.message
    assert result.monte_carlo.failures == 0  # every simulated unit of the verified bands fits


def test_a_row_kept_for_a_zero_slope_is_not_said_to_leave_the_output_unchanged(tmp_path):
    """The worked example's position rows have slope 0 at their nominal (a square root's kink),
    so the linear allocation keeps their bands; the report must not say that such a band does
    not change the output: the closed form (tolalloc.formula_example) gives the allocated
    bands' true worst case min as (bore - pin)_min / 2 - sqrt(2) * 2 * 0.005 with them and
    (bore - pin)_min / 2 with them zero."""
    from tolalloc.formula_model import ZERO_SLOPE

    path = tmp_path / "pin.xlsx"
    formula_example.write_workbook(path)
    wb = openpyxl.load_workbook(path)
    wb["Settings"].append(["method", "least-cost"])
    wb.save(path)
    result = run(read_workbook(path), RunOptions(samples=2000, seed=1))
    assert result.allocation.status == "optimal"
    rows = {r.id: r for r in result.allocation.rows}
    positions = ("xb", "yb", "xp", "yp")
    assert all(rows[i].at_limit == "zero-sensitivity" and rows[i].reason == ZERO_SLOPE
               for i in positions)
    gap = (rows["bore"].lower - rows["pin"].upper) / 2  # the smallest diameter difference / 2
    low = result.allocated_evaluation.worst_case["total"][0]
    assert low == pytest.approx(gap - math.sqrt(2) * 2 * 0.005, abs=1e-9)
    assert gap - low > 0.014  # the kept bands move the output's worst case by 0.0141 mm
    achieved = result.allocation.achieved  # the report's allocated column: the formula's
    assert achieved["worst_case_min"] == pytest.approx(low, abs=1e-12)
    assert achieved["lower_margin"] == pytest.approx(low - 0.0, abs=1e-12)


def test_formula_errors_are_located(tmp_path):
    path = _book(tmp_path / "bad.xlsx", [("model", "formula"), ("output_formula", "=SQRTT(A)+B"),
                                         ("lower_limit", 0), ("upper_limit", 1)], ROWS)
    with pytest.raises(WorkbookError) as caught:
        read_workbook(path)
    assert any(p.startswith("Settings!B3:") and "SQRTT" in p for p in caught.value.problems)
    path = _book(tmp_path / "both.xlsx", [("model", "formula"), ("output_formula", "=A"),
                                          ("output_cell", "Model!B1"), ("lower_limit", 0),
                                          ("upper_limit", 1)], ROWS)
    with pytest.raises(WorkbookError) as caught:
        read_workbook(path)
    assert caught.value.problems == [
        "Settings!B3: a formula model needs exactly one of output_formula (the formula over the "
        "contributor IDs) and output_cell (the cell that holds it, e.g. Model!B7)"]
    path = _book(tmp_path / "exact.xlsx", [("model", "formula"), ("output_formula", "=A"),
                                           ("lower_limit", 0), ("upper_limit", 20),
                                           ("yield_method", "exact")], ROWS)
    with pytest.raises(WorkbookError) as caught:
        read_workbook(path)
    assert caught.value.problems[0].startswith("Settings!B6: the exact method convolves a linear "
                                               "stack")


def test_a_formula_typed_as_a_formula_in_excel_is_read_as_its_text(tmp_path):
    # typed in Excel, =A-B is a formula cell (its saved result an error: A and B are IDs, not
    # names); the formula's text is what counts
    wb = openpyxl.Workbook()
    ws = wb.active
    ws.title = "Settings"
    for row in [["Key", "Value"], ["model", "formula"], ["output_formula", "=A-B"],
                ["lower_limit", 0], ["upper_limit", 10]]:
        ws.append(row)
    ws = wb.create_sheet("Contributors")
    for row in ROWS:
        ws.append(row)
    wb.save(tmp_path / "typed.xlsx")
    from tolalloc.xlsxio import ExcelError, save_workbook

    save_workbook(openpyxl.load_workbook(tmp_path / "typed.xlsx"), tmp_path / "saved.xlsx",
                  cached_values={("Settings", "B3"): ExcelError("#NAME?")}, mark_as_output=False)
    project = read_workbook(tmp_path / "saved.xlsx")
    assert project.formula.text == "=A-B"


def test_a_one_sided_window_is_verified_on_the_formula():
    # the verification's slack is 1e-9 of the window's size (tolalloc.allocation.window_size:
    # the finite limit for a one-sided window), not of its infinite width: the distance
    # SQRT(X^2+Y^2) of X = 3, Y = 4 with an upper limit only must come back at most 5.3 at the
    # far corner, which the nominal linearisation (slopes 0.6, 0.8) overshoots
    from tolalloc import formula_model
    from tolalloc.allocation import allocate
    from tolalloc.formula import compile_expression
    from tolalloc.project import formula_stack
    from tolalloc.stack import Contributor

    rows = tuple(Contributor(id=name, nominal=nominal, lower=-0.5, upper=0.5,
                             distribution="uniform") for name, nominal in (("X", 3.0), ("Y", 4.0)))
    formula = compile_expression("SQRT(X^2+Y^2)", ["X", "Y"])
    stack = formula_stack(formula, rows, "mm")
    result, allocated = formula_model.allocate(stack, formula, -math.inf, 5.3,
                                               method="least-cost", criterion="worst-case",
                                               yield_target=0.9973)
    assert result.status == "optimal"
    (x, y) = [(r.lower, r.upper) for r in result.rows]
    far = math.hypot(3.0 + x[1], 4.0 + y[1])  # the distance's largest value: the far corner
    assert 5.29 < far <= 5.3 + 5.3e-9
    # the nominal linearisation's own bands reach beyond it (the formula is convex)
    first = allocate(stack, -math.inf, 5.3, method="least-cost", criterion="worst-case",
                     yield_target=0.9973)
    (x, y) = [(r.lower, r.upper) for r in first.rows]
    assert math.hypot(3.0 + x[1], 4.0 + y[1]) > 5.3 + 1e-4
    assert "re-linearised 1 time" in result.message
