"""Silent misreads: sheets a person reads one way and a reader could read
another, with a wrong number and exit 0. Each test builds a workbook of that shape, works out
the number a person expects by hand, and asserts the warning that says what was assumed.
"""
from __future__ import annotations

import json
import math

import numpy as np
import openpyxl
import pytest

from libreoffice import recalculate, soffice_available
from tolalloc.cli import main
from tolalloc.errors import WorkbookError
from tolalloc.montecarlo import simulate
from tolalloc.project import build_stack
from tolalloc.reader import read_workbook
from tolalloc.stack import analyse


def _save(path, settings, contributors, *, hidden_rows=(), hidden_columns=(), extra=None,
          above=None):
    """A workbook with Settings (Key/Value) and Contributors; ``above`` rows go above the
    header; ``hidden_rows`` are sheet row numbers, ``hidden_columns`` letters."""
    wb = openpyxl.Workbook()
    ws = wb.active
    ws.title = "Settings"
    ws.append(["Key", "Value"])
    for row in settings:
        ws.append(list(row))
    sheet = wb.create_sheet("Contributors")
    for row in (above or []) + contributors:
        sheet.append(list(row))
    for r in hidden_rows:
        sheet.row_dimensions[r].hidden = True
    for letter in hidden_columns:
        sheet.column_dimensions[letter].hidden = True
    for title, cells in (extra or {}).items():
        other = wb.create_sheet(title)
        for coordinate, value in cells.items():
            other[coordinate] = value
    wb.save(path)
    return path


def _stack(path):
    project = read_workbook(path)
    s = project.settings
    return project, analyse(build_stack(project), s.lower_limit, s.upper_limit)


def _run_json(capsys, path) -> dict:
    main(["run", str(path), "--json", "--no-output"])
    return json.loads(capsys.readouterr().out)


WINDOW = [("model", "linear"), ("lower_limit", -0.25), ("upper_limit", 0.25)]


# ------------------------------------------------------------------------------------------
# 1. an ID that reads like a total never drops a row by itself
# ------------------------------------------------------------------------------------------

def test_a_row_called_stack_among_the_contributors_is_counted_and_said(tmp_path, capsys):
    path = _save(tmp_path / "stack.xlsx", WINDOW, [
        ["ID", "Lower", "Upper", "Sensitivity"], ["a", -0.1, 0.1, 1], ["stack", -0.1, 0.1, 1],
        ["b", -0.1, 0.1, 1]])
    project, result = _stack(path)
    # three rows of +-0.1 adding 1:1: worst case +-0.3, outside the +-0.25 window
    assert [c.id for c in project.contributors] == ["a", "stack", "b"]
    assert result.worst_case["total"] == pytest.approx((-0.3, 0.3))
    warning = ("Contributors!A3: 'stack' reads like a total but sits among the contributors "
               "with a band of its own: read as a contributor; if it is a subtotal of the rows "
               "above, delete it or make its cells formulas over them")
    assert warning in project.warnings
    document = _run_json(capsys, path)
    assert warning in document["warnings"]
    assert (document["worst_case"]["min"], document["worst_case"]["max"]) == \
        pytest.approx((-0.3, 0.3))


def test_summary_rows_are_skipped_only_when_they_are_summaries_and_it_is_a_warning(tmp_path,
                                                                                   capsys):
    path = _save(tmp_path / "sums.xlsx", WINDOW, [
        ["ID", "Lower", "Upper", "Sensitivity"], ["a", -0.1, 0.1, 1], ["b", -0.05, 0.05, -1],
        ["Subtotal", "=SUM(B2:B3)", "=SUM(C2:C3)", None],   # a formula over the rows above
        ["sum", -0.02, 0.02, 1],                              # a band among the rows: a part
        ["c", -0.01, 0.01, 1],
        ["Total", -0.18, 0.18, None]])                        # typed, below every part
    project, result = _stack(path)
    # a, b, sum, c count: 0.1 + 0.05 + 0.02 + 0.01 = 0.18
    assert [c.id for c in project.contributors] == ["a", "b", "sum", "c"]
    assert result.worst_case["total"] == pytest.approx((-0.18, 0.18))
    expected = [
        "Contributors!A4: skipped: 'Subtotal' is a total of the rows above (its values are "
        "formulas over them), not a contributor",
        "Contributors!A7: skipped: 'Total' below the contributors reads as a total, not a "
        "contributor; if it is a part of the stack, rename its ID",
        "Contributors!A5: 'sum' reads like a total but sits among the contributors with a band "
        "of its own: read as a contributor; if it is a subtotal of the rows above, delete it or "
        "make its cells formulas over them"]
    assert list(project.warnings) == expected
    assert _run_json(capsys, path)["warnings"] == expected  # run and the JSON say it too


def test_a_part_whose_name_starts_like_a_total_is_a_part_even_as_the_last_row(tmp_path):
    path = _save(tmp_path / "names.xlsx", WINDOW, [
        ["ID", "Lower", "Upper", "Sensitivity"], ["Mean diameter", -0.1, 0.1, 1],
        ["Stack washer", -0.05, 0.05, 1], ["Gap ring", -0.02, 0.02, -1]])
    project, result = _stack(path)
    # all three are parts: +-(0.1 + 0.05 + 0.02)
    assert [c.id for c in project.contributors] == ["Mean diameter", "Stack washer", "Gap ring"]
    assert result.worst_case["total"] == pytest.approx((-0.17, 0.17))
    assert project.warnings == ()


def test_a_formula_model_keeps_a_row_called_stack_in_its_formula(tmp_path, capsys):
    settings = [("model", "formula"), ("lower_limit", 4), ("upper_limit", 6),
                ("output_cell", "Model!B1")]
    path = _save(tmp_path / "formula.xlsx", settings, [
        ["ID", "Nominal", "Lower", "Upper"], ["a", 1, -0.1, 0.1], ["stack", 2, -0.1, 0.1],
        ["b", 3, -0.1, 0.1]], extra={"Model": {"B1": "=Contributors!B2*Contributors!B3+Contributors!B4"}})
    document = _run_json(capsys, path)
    # a*stack + b over the box: min 0.9*1.9 + 2.9 = 4.61, max 1.1*2.1 + 3.1 = 5.41 (with stack
    # held at its nominal 2 it would be 4.7 .. 5.3)
    assert document["nonlinear"]["worst_case"]["min"] == pytest.approx(0.9 * 1.9 + 2.9)
    assert document["nonlinear"]["worst_case"]["max"] == pytest.approx(1.1 * 2.1 + 3.1)
    assert document["nonlinear"]["ids"] == ["a", "stack", "b"]


# ------------------------------------------------------------------------------------------
# 2. hidden rows and columns, autofilters
# ------------------------------------------------------------------------------------------

#: a gap: housing minus a spacer, a shaft and a shim; 'spacer rev A' is superseded and hidden
GAP = [["ID", "Nominal", "Lower", "Upper", "Sensitivity"],
       ["housing", 30, -0.1, 0.1, 1],
       ["spacer rev A", 5, -0.05, 0.05, -1],
       ["spacer rev B", 5, -0.03, 0.03, -1],
       ["shaft", 20, -0.05, 0.05, -1],
       ["shim", 1, -0.01, 0.01, -1]]
GAP_WINDOW = [("model", "linear"), ("lower_limit", 3.5), ("upper_limit", 4.5)]
#: what a person sees (rev A hidden): 30 - 5 - 20 - 1 = 4, +-(0.1 + 0.03 + 0.05 + 0.01)
VISIBLE = (4 - 0.19, 4 + 0.19)
#: every row: 30 - 5 - 5 - 20 - 1 = -1, +-(0.19 + 0.05)
EVERY_ROW = (-1 - 0.24, -1 + 0.24)
LEFT_OUT = ("Contributors: 1 hidden row left out: Contributors!A3 ('spacer rev A') "
            "(hidden_rows = exclude: the table as a person sees it, as Excel's SUBTOTAL(109) "
            "adds it; SUM would count it); set hidden_rows to include to count it")


def test_a_hidden_row_is_left_out_by_default_and_named(tmp_path, capsys):
    path = _save(tmp_path / "hidden.xlsx", GAP_WINDOW, GAP, hidden_rows=[3])
    project, result = _stack(path)
    assert result.worst_case["total"] == pytest.approx(VISIBLE)
    assert [c.id for c in project.contributors] == ["housing", "spacer rev B", "shaft", "shim"]
    assert project.warnings == (LEFT_OUT,)
    assert LEFT_OUT in _run_json(capsys, path)["warnings"]


def test_hidden_rows_include_counts_them_and_says_how_to_leave_them_out(tmp_path):
    path = _save(tmp_path / "include.xlsx", GAP_WINDOW + [("hidden_rows", "include")], GAP,
                 hidden_rows=[3])
    project, result = _stack(path)
    assert result.worst_case["total"] == pytest.approx(EVERY_ROW)
    assert project.warnings == (
        "Contributors: 1 hidden row counted: Contributors!A3 ('spacer rev A') (hidden_rows = "
        "include at Settings!B5, as Excel's SUM adds it; the sheet does not show it); set "
        "hidden_rows to exclude to leave it out",)


def test_rows_hidden_by_an_autofilter_name_the_filter(tmp_path):
    path = tmp_path / "filter.xlsx"
    _save(path, GAP_WINDOW, GAP, hidden_rows=[3])
    wb = openpyxl.load_workbook(path)
    ws = wb["Contributors"]
    ws.auto_filter.ref = "A1:E6"
    ws.auto_filter.add_filter_column(0, ["housing", "spacer rev B", "shaft", "shim"])
    wb.save(path)
    project, result = _stack(path)
    assert result.worst_case["total"] == pytest.approx(VISIBLE)
    assert project.warnings == (
        "Contributors: 1 hidden row, filtered out by the autofilter on Contributors!A1:E6, left "
        "out: Contributors!A3 ('spacer rev A') (hidden_rows = exclude: the table as a person sees "
        "it, as Excel's SUBTOTAL(109) adds it; SUM would count it); set hidden_rows to include "
        "to count it",)


@pytest.mark.skipif(not soffice_available(), reason="LibreOffice is not installed")
def test_hidden_rows_and_filters_survive_a_libreoffice_save(tmp_path):
    path = tmp_path / "filter.xlsx"
    _save(path, GAP_WINDOW, GAP, hidden_rows=[3])
    wb = openpyxl.load_workbook(path)
    wb["Contributors"].auto_filter.ref = "A1:E6"
    wb["Contributors"].auto_filter.add_filter_column(0, ["housing", "spacer rev B", "shaft", "shim"])
    wb.save(path)
    saved = recalculate(path, tmp_path / "lo")  # LibreOffice writes hidden="true"
    project, result = _stack(saved)
    assert result.worst_case["total"] == pytest.approx(VISIBLE)
    assert len(project.warnings) == 1
    assert project.warnings[0].startswith("Contributors: 1 hidden row, filtered out by the "
                                          "autofilter on Contributors!A1:E6, left out: "
                                          "Contributors!A3 ('spacer rev A')")


def test_a_hidden_column_the_reader_would_use_is_left_out_and_named(tmp_path):
    rows = [["ID", "Lower", "Upper", "Sensitivity", "Tolerance"], ["a", -0.1, 0.1, 1, "±0.5"],
            ["b", -0.1, 0.1, 1, "±0.5"]]  # an old tolerance column, hidden
    path = _save(tmp_path / "column.xlsx", WINDOW, rows, hidden_columns=["E"])
    project, result = _stack(path)
    assert result.worst_case["total"] == pytest.approx((-0.2, 0.2))  # Lower/Upper only
    assert project.warnings == (
        "Contributors: 1 hidden column not read: 'Tolerance' (Contributors!E1, Tolerance) "
        "(hidden_columns = exclude: the table as a person sees it); set hidden_columns to "
        "include to read it",)
    path = _save(tmp_path / "column-in.xlsx", WINDOW + [("hidden_columns", "include")], rows,
                 hidden_columns=["E"])
    with pytest.raises(WorkbookError) as error:
        read_workbook(path)  # read, the hidden column disagrees with Lower/Upper: said
    assert "Contributors!E2: the Tolerance give the band [-0.5, 0.5] mm but the Lower/Upper" \
        in str(error.value)


def test_a_formula_that_reads_a_left_out_row_is_an_error(tmp_path):
    settings = [("model", "formula"), ("lower_limit", 4), ("upper_limit", 6),
                ("output_cell", "Model!B1")]
    path = _save(tmp_path / "hidden-formula.xlsx", settings, [
        ["ID", "Nominal", "Lower", "Upper"], ["a", 1, -0.1, 0.1], ["old", 2, -0.1, 0.1],
        ["b", 3, -0.1, 0.1]], hidden_rows=[3],
        extra={"Model": {"B1": "=Contributors!B2*Contributors!B3+Contributors!B4"}})
    with pytest.raises(WorkbookError) as error:
        read_workbook(path)
    assert error.value.problems == [
        "Contributors!B3: the output formula reads this cell, but its row is not a contributor "
        "(a hidden row): the formula would count it at its typed value without its band; set "
        "hidden_rows to include, or take the row out of the formula"]


def test_a_formula_that_reads_a_skipped_summary_row_is_an_error(tmp_path):
    settings = [("model", "formula"), ("lower_limit", 4), ("upper_limit", 8),
                ("output_cell", "Model!B1")]
    path = _save(tmp_path / "total-formula.xlsx", settings, [
        ["ID", "Nominal", "Lower", "Upper"], ["a", 1, -0.1, 0.1], ["b", 3, -0.1, 0.1],
        ["Total", 2, -0.1, 0.1]],
        extra={"Model": {"B1": "=Contributors!B2*Contributors!B4+Contributors!B3"}})
    with pytest.raises(WorkbookError) as error:
        read_workbook(path)
    assert error.value.problems == [
        "Contributors!B4: the output formula reads this cell, but its row is not a contributor "
        "('Total' below the contributors reads as a total): the formula would count it at its "
        "typed value without its band; take the row out of the formula, or rename its ID so "
        "that it is read as a contributor"]


# ------------------------------------------------------------------------------------------
# 3. Qty: n independent identical parts
# ------------------------------------------------------------------------------------------

BEARINGS = [["ID", "Nominal", "Lower", "Upper", "Sensitivity", "Qty"],
            ["housing", 40, -0.1, 0.1, 1, None],
            ["bearing", 19.75, -0.05, 0.05, -1, 2]]


def test_qty_is_n_independent_parts_in_every_statistic(tmp_path):
    path = _save(tmp_path / "qty.xlsx", [("model", "linear"), ("lower_limit", 0.35),
                                         ("upper_limit", 0.65)], BEARINGS)
    project, result = _stack(path)
    # by hand: 40 - 2 x 19.75 = 0.5; worst case +-(0.1 + 2 x 0.05) = +-0.2;
    # sigma^2 = 0.2^2/12 + 2 x 0.1^2/12 (two independent uniform bearings), not 4 x 0.1^2/12
    assert result.nominal["total"] == pytest.approx(0.5)
    assert result.worst_case["total"] == pytest.approx((0.3, 0.7))
    assert result.rss_sigma == pytest.approx(math.sqrt(0.2 ** 2 / 12 + 2 * 0.1 ** 2 / 12))
    assert [c.id for c in project.contributors] == ["housing", "bearing (1 of 2)",
                                                    "bearing (2 of 2)"]
    assert ("Contributors!F3: Qty 2: 'bearing' is 2 independent identical parts in the chain, "
            "read as the rows 'bearing (1 of 2)' .. 'bearing (2 of 2)': nominal x 2, worst-case "
            "band x 2, variance x 2 (the RSS band x sqrt(2))") in project.notes
    # brute force: the chain with the two bearings as separate rows
    n = 400_000
    rng = np.random.default_rng(20261223)
    gap = (40 + rng.uniform(-0.1, 0.1, n) - (19.75 + rng.uniform(-0.05, 0.05, n))
           - (19.75 + rng.uniform(-0.05, 0.05, n)))
    brute = float(np.mean((gap >= 0.35) & (gap <= 0.65)))
    # one bearing's deviation taken twice (the wrong model): housing + 2 x bearing
    wrong = 40 + rng.uniform(-0.1, 0.1, n) - 2 * (19.75 + rng.uniform(-0.05, 0.05, n))
    wrong_yield = float(np.mean((wrong >= 0.35) & (wrong <= 0.65)))
    simulated = simulate(build_stack(project), 0.35, 0.65, samples=n, rng=7)
    error = 4 * math.sqrt(2 * brute * (1 - brute) / n)
    assert abs(simulated.yield_ - brute) < error
    assert abs(simulated.yield_ - wrong_yield) > 5 * error  # the test tells the two apart
    assert simulated.total.std == pytest.approx(gap.std(), rel=0.01)


def test_a_qty_row_shows_the_shares_of_all_its_parts_in_the_results_copy(tmp_path):
    path = _save(tmp_path / "qty.xlsx", [("model", "linear"), ("lower_limit", 0.35),
                                         ("upper_limit", 0.65), ("samples", 1000),
                                         ("seed", 1)], BEARINGS)
    assert main(["run", str(path)]) == 0
    sheet = openpyxl.load_workbook(tmp_path / "qty.results.xlsx")["Contributors"]
    header = {cell.value: cell.column for cell in sheet[1] if cell.value}
    variance = next(c for h, c in header.items() if h.startswith("Variance share"))
    worst = next(c for h, c in header.items() if h.startswith("Worst-case share"))
    # by hand: variances 0.2^2/12 (housing) and 2 x 0.1^2/12 (both bearings), so the shares
    # are 2/3 and 1/3; worst-case contributions 0.1 and 2 x 0.05, so 1/2 each
    assert sheet.cell(2, variance).value == pytest.approx(2 / 3)
    assert sheet.cell(3, variance).value == pytest.approx(1 / 3)
    assert sheet.cell(2, worst).value == pytest.approx(0.5)
    assert sheet.cell(3, worst).value == pytest.approx(0.5)
    comment = sheet.cell(3, 1).comment.text
    assert "This row is 2 identical independent parts (its Qty)" in comment


def test_qty_must_be_a_whole_number_of_parts_and_every_bad_one_is_listed(tmp_path):
    rows = [["ID", "Lower", "Upper", "Sensitivity", "Qty"], ["a", -0.1, 0.1, 1, 0],
            ["b", -0.1, 0.1, 1, 2.5], ["c", -0.1, 0.1, 1, "two"], ["d", -0.1, 0.1, 1, 1]]
    path = _save(tmp_path / "bad.xlsx", WINDOW, rows)
    with pytest.raises(WorkbookError) as error:
        read_workbook(path)
    expected = "expected a whole number of identical parts, 1 or more (blank: 1)"
    assert error.value.problems == [
        f"Contributors!E2: Qty 0 is not a number of parts; {expected}",
        f"Contributors!E3: Qty 2.5 is not a number of parts; {expected}",
        f"Contributors!E4: 'two' is not a number; {expected}"]


def test_a_formula_model_refuses_a_qty_and_says_what_to_write(tmp_path):
    settings = [("model", "formula"), ("lower_limit", 0), ("upper_limit", 1),
                ("output_formula", "=housing-bearing")]
    path = _save(tmp_path / "qty-formula.xlsx", settings, [
        ["ID", "Nominal", "Lower", "Upper", "Quantity"], ["housing", 40, -0.1, 0.1, None],
        ["bearing", 19.75, -0.05, 0.05, 2]])
    with pytest.raises(WorkbookError) as error:
        read_workbook(path)
    assert error.value.problems == [
        "Contributors!E3: Qty 2: a formula model reads each contributor once, through its cell "
        "in the formula, so a Qty cannot say how often 'bearing' counts; give each of the 2 "
        "parts a row of its own (e.g. bearing_1 .. bearing_2) and use each in the formula, or "
        "clear the Qty"]


def test_a_column_of_numbers_no_reader_uses_is_a_run_warning(tmp_path, capsys):
    rows = [["ID", "Lower", "Upper", "Sensitivity", "Parts per set", "Drawing"],
            ["a", -0.1, 0.1, 1, 2, "D-1"], ["b", -0.1, 0.1, 1, 1, "D-2"]]
    path = _save(tmp_path / "unused.xlsx", WINDOW, rows)
    warning = ("Contributors!E1: the column 'Parts per set' holds numbers but is not a column "
               "tolalloc reads, so they change nothing; if they count or scale the rows (a "
               "quantity, a sensitivity), rename the header or map it in a 'Columns' sheet")
    assert _run_json(capsys, path)["warnings"] == [warning]
    project = read_workbook(path)  # the text column stays a note
    assert "Contributors: columns not used by tolalloc (kept as they are): 'Drawing' (F1)" \
        in project.notes


# ------------------------------------------------------------------------------------------
# 4. a unit stated only in the title
# ------------------------------------------------------------------------------------------

def test_a_unit_legend_above_the_table_is_the_unit_of_the_columns_without_one(tmp_path, capsys):
    settings = [("model", "linear"), ("lower_limit", 4.9), ("upper_limit", 5.1)]
    rows = [["ID", "Nominal", "Lower", "Upper", "Sensitivity"],
            ["a", 10, -20, 20, 1], ["b", 5, -10, 10, -1]]
    path = _save(tmp_path / "legend.xlsx", settings, rows,
                 above=[["Gap stack, drawing 4711"], ["All tolerances in µm"], [None]])
    project, result = _stack(path)
    # deviations in um, nominals in mm (the sheet's unit): 10 - 5 = 5, +-(0.020 + 0.010)
    assert result.worst_case["total"] == pytest.approx((4.97, 5.03))
    assert [c.unit for c in project.contributors] == ["um", "um"]
    warning = ("Contributors!A2: 'All tolerances in µm' is read as the unit of 'Lower', 'Upper' "
               "(their headers give none): um, not the sheet's mm; a unit in a header "
               "(Lower [mm]) or a row's Unit says otherwise")
    assert project.warnings == (warning,)  # and no 'absolute sizes' misdiagnosis
    assert _run_json(capsys, path)["warnings"] == [warning]


def test_a_dimensions_legend_covers_the_nominal_too(tmp_path):
    settings = [("model", "linear"), ("lower_limit", 126), ("upper_limit", 128)]
    rows = [["ID", "Nominal", "Lower", "Upper", "Sensitivity"],
            ["a", 10, -0.2, 0.2, 1], ["b", 5, -0.1, 0.1, -1]]
    path = _save(tmp_path / "dims.xlsx", settings, rows, above=[["All dimensions in inches."]])
    project, result = _stack(path)
    # every length in inches, the output in mm (the default): (10 - 5) x 25.4 = 127 mm,
    # +-(0.2 + 0.1) x 25.4
    assert result.nominal["total"] == pytest.approx(5 * 25.4)
    assert result.worst_case["total"] == pytest.approx((4.7 * 25.4, 5.3 * 25.4))
    assert project.warnings == (
        "Contributors!A1: 'All dimensions in inches.' is read as the unit of 'Nominal', "
        "'Lower', 'Upper' (their headers give none): in, not the sheet's mm; a unit in a header "
        "(Lower [mm]) or a row's Unit says otherwise",)


def test_a_title_block_unit_beside_a_settings_sheet_is_a_legend_and_other_keys_are_said(tmp_path):
    settings = [("model", "linear"), ("lower_limit", 4.9), ("upper_limit", 5.1)]
    rows = [["ID", "Nominal", "Lower", "Upper", "Sensitivity"],
            ["a", 10000, -20, 20, 1], ["b", 5000, -10, 10, -1]]
    path = _save(tmp_path / "title-unit.xlsx", settings, rows,
                 above=[["Units:", "µm"], ["Output unit", "in"], [None]])
    project, result = _stack(path)
    # the title's unit covers every length column: 10000 um - 5000 um = 5 mm, +-(20 + 10) um;
    # the output stays in mm (the Settings sheet gives no output_unit)
    assert result.nominal["total"] == pytest.approx(5.0)
    assert result.worst_case["total"] == pytest.approx((4.97, 5.03))
    assert project.warnings == (
        "Contributors!B2: the title block's 'Output unit' = 'in' is not read: the workbook has "
        "a Settings sheet, and it gives no output_unit; add output_unit there",
        "Contributors!B1: the title block's 'Units' = 'µm' is read as the unit of 'Nominal', "
        "'Lower', 'Upper' (their headers give none): um, not the sheet's mm; a unit in a header "
        "(Lower [mm]) or a row's Unit says otherwise")


def test_lengths_read_in_a_non_mm_output_unit_are_a_warning(tmp_path, capsys):
    """output_unit um and no length_unit: a 20.024 mm bore written as 20.024 is read as
    20.024 um. The rule is the README's (lengths take the output unit), but a person reads
    mm, so the run says it among its warnings, at the cell, not only as a reading note: the
    gap [0.016, 0.032] in the output unit by hand (20.024 - 20.000 -+ 0.008)."""
    path = _save(tmp_path / "um.xlsx",
                 [("model", "linear"), ("lower_limit", 0), ("upper_limit", 20),
                  ("output_unit", "um")],
                 [["ID", "Nominal", "Lower", "Upper", "Sensitivity"],
                  ["Housing", 20.024, -0.004, 0.004, 1], ["Shaft", 20.0, -0.004, 0.004, -1]])
    document = _run_json(capsys, path)
    assert document["worst_case"]["min"] == pytest.approx(0.016, abs=1e-9)
    assert document["worst_case"]["max"] == pytest.approx(0.032, abs=1e-9)
    assert "Settings!B5: lengths without a unit (Nominal, bands, limits) are read in um, the " \
           "output unit, not mm; set length_unit to say otherwise" in document["warnings"]


def test_a_row_unit_that_leaves_the_nominal_in_the_sheet_unit_is_a_warning(tmp_path, capsys):
    """A Unit column of 'in' applies to the deviations only; the Nominal is read in the sheet's
    mm (the README's rule). A person may read the Nominal in inches too, so the run warns once,
    at the Nominal header, naming the rows: deviations 0.002 in = 0.0508 mm by hand."""
    path = _save(tmp_path / "in.xlsx", WINDOW,
                 [["ID", "Nominal", "Lower", "Upper", "Unit", "Sensitivity"],
                  ["A", 2.0, -0.002, 0.002, "in", 1], ["B", 1.99, -0.001, 0.001, "in", -1]])
    document = _run_json(capsys, path)
    bands = {c["id"]: (c["lower"], c["upper"]) for c in document["contributors"]}
    assert bands["A"] == pytest.approx((-0.0508, 0.0508), abs=1e-12)
    assert ("Contributors!B1: 2 rows with Unit in (B2, B3): the Unit applies to the deviations; "
            "their Nominals are read in mm (the sheet's length unit); write 'Nominal [in]' or "
            "set length_unit if they are in in too") in document["warnings"]


@pytest.mark.parametrize("written", ["in (inches)", "in [inch]", "µm (microns)"])
def test_an_output_unit_with_a_note_in_brackets_is_that_unit(tmp_path, capsys, written):
    """'in (inches)' is the inch, as a bracketed note is left out of every key and choice: the
    same run as with the plain spelling (it was read as a unit that is not a length, and the
    inch rows' worst case came out in mm, 25.4 times too large)."""
    plain = "um" if written.startswith("µ") else "in"
    documents = []
    for unit in (written, plain):
        path = _save(tmp_path / "u.xlsx", [("model", "linear"), ("lower_limit", 0),
                                           ("upper_limit", 0.02), ("output_unit", unit)],
                     [["ID", "Nominal", "Lower", "Upper", "Sensitivity"],
                      ["A", 2.0, -0.002, 0.002, 1], ["B", 1.99, -0.001, 0.001, -1]])
        documents.append(_run_json(capsys, path))
    assert documents[0]["unit"] == plain
    assert documents[0]["worst_case"] == documents[1]["worst_case"]
    if plain == "in":  # 2.0 - 1.99 -+ 0.003 in, by hand
        assert documents[0]["worst_case"]["min"] == pytest.approx(0.007, abs=1e-12)


def test_a_copied_sheet_does_not_stand_in_for_the_one_it_copies(tmp_path, capsys):
    """Excel names a copied sheet 'Settings (2)'; the bracket is left out when sheets are
    matched, so a copy placed first among the tabs was read in place of Settings (its window
    [4.5, 5.5], not Settings' [4.9, 5.1]) and of Contributors, silently. The sheet spelled as
    the template's is read whatever the tabs' order; with copies only, the read stops."""
    rows = [["ID", "Nominal", "Lower", "Upper", "Sensitivity"], ["A", 10, -0.02, 0.02, 1],
            ["B", 5, -0.01, 0.01, -1]]
    path = _save(tmp_path / "copies.xlsx", [("model", "linear"), ("lower_limit", 4.9),
                                             ("upper_limit", 5.1)], rows)
    wb = openpyxl.load_workbook(path)
    old = wb.create_sheet("Settings (old)", 0)
    for row in (["Key", "Value"], ["model", "linear"], ["lower_limit", 4.5], ["upper_limit", 5.5]):
        old.append(row)
    copy = wb.create_sheet("Contributors (2)", 0)
    for row in [rows[0], ["A", 10, -0.05, 0.05, 1], ["B", 5, -0.01, 0.01, -1]]:
        copy.append(row)
    wb.save(path)
    document = _run_json(capsys, path)
    assert (document["limits"]["lower"], document["limits"]["upper"]) == (4.9, 5.1)
    bands = {c["id"]: (c["lower"], c["upper"]) for c in document["contributors"]}
    assert bands["A"] == (-0.02, 0.02)

    del wb["Settings"]
    wb.create_sheet("Settings (new)").append(["Key", "Value"])
    wb.save(path)
    assert main(["check", str(path)]) == 2
    assert (f"{path}: 2 sheets read as 'Settings' ('Settings (old)', 'Settings (new)'); name "
            "the one to read 'Settings' and rename or delete the others") in capsys.readouterr().err


def test_min_max_limits_that_look_like_deviations_are_a_warning(tmp_path, capsys):
    """Min / Max are absolute sizes (the template's Min limit / Max limit): -0.005 .. 0.005
    around a 10 mm Nominal is a part of about 0 mm, band -10.005 .. -9.995 mm by hand. A
    person may have meant deviations, so the run says what it read, at the header, naming
    the rows."""
    path = _save(tmp_path / "minmax.xlsx", WINDOW,
                 [["ID", "Nominal", "Min", "Max", "Sensitivity"],
                  ["A", 10, -0.005, 0.005, 1], ["B", 5, 4.99, 5.01, -1],
                  ["C", 5, -0.01, 0.01, -1]])
    document = _run_json(capsys, path)
    bands = {c["id"]: (c["lower"], c["upper"]) for c in document["contributors"]}
    assert bands["A"] == pytest.approx((-10.005, -9.995), abs=1e-12)
    assert bands["B"] == pytest.approx((-0.01, 0.01), abs=1e-12)  # real limits: no warning
    assert ("Contributors!C1: 2 rows (C2:D2, C4:D4) give Min / Max limits near 0, less than "
            "half their Nominal: read as absolute sizes, as the columns say (the band is Min - "
            "Nominal .. Max - Nominal, a part of about 0 size); if they are deviations, put "
            "them under Lower / Upper") in document["warnings"]


@pytest.mark.parametrize("written", ["normal (±4σ)", "Normal (2σ)", "normal [Cp 1.33]"])
def test_a_spread_in_the_distribution_s_brackets_is_refused(tmp_path, capsys, written):
    """A bracket is a note left out of a choice, so 'normal (±4σ)' was read as normal with the
    band at ±3 sigma (sigma 0.010 of a ±0.03 band, not 0.0075), silently. A bracket holding a
    number is refused at its cell, with where the spread goes."""
    path = _save(tmp_path / "law.xlsx", WINDOW,
                 [["ID", "Nominal", "Lower", "Upper", "Sensitivity", "Distribution"],
                  ["A", 10, -0.03, 0.03, 1, written], ["B", 5, -0.01, 0.01, -1, "normal (usual)"]])
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    bracket = written[written.index("(" if "(" in written else "["):]
    assert f"Contributors!F2: '{written}': the bracket '{bracket}' gives a spread" in err
    assert "a band of ±k sigma is Cp = k/3; blank: ±3 sigma" in err
    assert "F3" not in err  # a bracket without a number is a note, read as before


def test_a_hidden_contributors_sheet_is_read_with_a_warning(tmp_path, capsys):
    """A hidden sheet named Contributors is the table read, while the visible 'Stack' that a
    person sees holds other bands (A +-0.05 against the hidden +-0.02): the run says so."""
    rows = [["ID", "Nominal", "Lower", "Upper", "Sensitivity"], ["A", 10, -0.02, 0.02, 1],
            ["B", 5, -0.01, 0.01, -1]]
    path = _save(tmp_path / "hidden.xlsx", WINDOW, rows)
    wb = openpyxl.load_workbook(path)
    wb["Contributors"].sheet_state = "hidden"
    stack = wb.create_sheet("Stack", 0)
    for row in [rows[0], ["A", 10, -0.05, 0.05, 1], ["B", 5, -0.01, 0.01, -1]]:
        stack.append(row)
    wb.save(path)
    document = _run_json(capsys, path)
    assert {c["id"]: c["upper"] for c in document["contributors"]}["A"] == 0.02
    assert ("Contributors: the sheet is hidden, and its table is the one read (a person opening "
            "the workbook does not see it); the visible 'Stack' also holds a contributors table, "
            "not read; unhide 'Contributors' to check it, or delete it") in document["warnings"]


@pytest.mark.parametrize("written", ["+0.05", "-0.02", -0.02])
def test_a_signed_bare_tolerance_is_refused(tmp_path, capsys, written):
    """A bare number in a Tolerance column is read as ± (and said in the notes), but a sign
    says one side: '+0.05' was read as ±0.05 where a person reads +0.05/0. It is refused at
    its cell with both spellings to choose from."""
    path = _save(tmp_path / "signed.xlsx", WINDOW,
                 [["ID", "Nominal", "Tolerance", "Sensitivity"], ["A", 10, written, 1],
                  ["B", 5, "±0.01", -1]])
    assert main(["check", str(path)]) == 2
    shown = str(written).lstrip("+-")
    sign = "-" if str(written).startswith("-") else "+"
    assert (f"Contributors!C2: {written!r} is not a tolerance: its sign says it is one side of "
            f"a band, above or below the nominal, and a bare number is read as ±; write "
            f"{sign}{shown}/0 for one side or ±{shown} for both") in capsys.readouterr().err


def test_a_tol_minus_column_of_mixed_signs_names_its_unsigned_cells(tmp_path, capsys):
    """A 'Tol -' column with and without minus signs is read as signed, so an unsigned 0.01
    lies above the nominal (A: +0.01 .. +0.02 by the reading); the warning names the cell to
    check, D2, not only the header."""
    path = _save(tmp_path / "mixed.xlsx", WINDOW,
                 [["ID", "Nominal", "Tol +", "Tol -", "Sensitivity"], ["A", 10, 0.02, 0.01, 1],
                  ["B", 5, 0.01, -0.01, -1]])
    document = _run_json(capsys, path)
    bands = {c["id"]: (c["lower"], c["upper"]) for c in document["contributors"]}
    assert bands["A"] == (0.01, 0.02)
    assert ("Contributors!D1: 'Tol -' mixes values with and without a minus sign; they are read "
            "as signed deviations (a positive value sits above nominal): check the rows without "
            "a sign (D2)") in document["warnings"]
