"""Tests of tolalloc.writer on real files, checked in LibreOffice Calc where it matters.

Expected numbers come from the tool's own computations that the writer does not use for
the value in question (tolalloc.allocation's verified ``achieved``, tolalloc.stack.analyse on
a stack with an edited band), from LibreOffice's recalculation, or from the input workbook.
Parts of the document the pipeline does not produce yet (monte_carlo, exact, stagger) are
FIXTURES built by hand below: they test the layout, not any number.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import math
import shutil
import zipfile
from pathlib import Path

import numpy as np
import openpyxl
import pandas as pd
import pytest
from openpyxl.chart import BarChart, Reference
from openpyxl.comments import Comment
from openpyxl.styles import Alignment, Border, Font, PatternFill, Side
from openpyxl.workbook.defined_name import DefinedName
from openpyxl.worksheet.datavalidation import DataValidation

from conftest import SHAPE_ANCHOR
from libreoffice import recalculated_values, soffice_available
from tolalloc import report, rv, writer, xlsxio
from tolalloc.schema import COLUMNS

#: the template's columns; the output columns of the results start right of them
TEMPLATE = len(COLUMNS)


def col(letter: str) -> str:
    """A column letter of the 22-column template of this file's first version, moved by the
    columns the template has gained since."""
    from openpyxl.utils import column_index_from_string, get_column_letter

    return get_column_letter(column_index_from_string(letter) + TEMPLATE - 22)
from tolalloc.errors import OutputError
from tolalloc.pipeline import RunOptions, run
from tolalloc.reader import read_workbook
from tolalloc.schema import (COLUMNS_BY_KEY, OUTPUT_ALLOCATED_LOWER, OUTPUT_AT_LIMIT,
                             OUTPUT_SENSITIVITY, OUTPUT_SOURCE, OUTPUT_VARIANCE_SHARE, normalise)
from tolalloc.sheets import Book, Column
from tolalloc.stack import analyse

SAMPLE = Path(__file__).resolve().parent.parent / "samples" / "RV-40E-121.xlsx"
needs_soffice = pytest.mark.skipif(not soffice_available(),
                                   reason="LibreOffice (soffice) is not installed; "
                                          "apt-get install libreoffice-calc-nogui")

def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def close(a: float, b: float, rel: float = 1e-9, absolute: float = 1e-12) -> bool:
    return math.isclose(a, b, rel_tol=rel, abs_tol=absolute)


def set_settings(path: Path, **values) -> None:
    """Change Settings values of a copy of the sample (plain openpyxl; no formulas in it)."""
    workbook = openpyxl.load_workbook(path)
    sheet = workbook["Settings"]
    for row in sheet.iter_rows(min_row=2):
        if row[0].value in values:
            row[1].value = values[row[0].value]
    workbook.save(path)


def fixture_document(result) -> dict:
    """report.to_dict plus hand-made Monte Carlo / exact / stagger parts (FIXTURES, not results)."""
    document = report.to_dict(result)
    edges = [-0.8 + 0.2 * i for i in range(11)]           # 10 bins over [-0.8, 1.2]
    counts = [5, 40, 300, 1500, 3000, 3000, 1500, 500, 130, 25]
    document["monte_carlo"] = {
        "samples": sum(counts), "seed": 121, "yield": 0.70, "yield_ci95": [0.691, 0.709],
        "below_lower": 0.28, "above_upper": 0.02, "mean": 0.15, "std": 0.29,
        "percentiles": {"0.135": -0.7, "1": -0.5, "50": 0.15, "99": 0.8, "99.865": 1.0},
        "min": -0.8, "max": 1.2,
        "stages": {"stage1": {"min": -0.03, "max": 0.11, "mean": 0.04},
                   "stage2": {"min": -1.2, "max": 1.2, "mean": 0.01}},
        "variance_share": {c["id"]: c["variance_share"] for c in document["contributors"]},
        "histogram": {"edges": edges, "counts": counts}}
    document["exact"] = {"yield": 0.7001, "mean": 0.1541, "std": 0.2883}
    document["stagger"] = {"angle": 0.5, "yield": 0.93, "preload": {"max": 0.2, "mean": 0.05}}
    return document


@pytest.fixture(scope="module")
def allocated(tmp_path_factory):
    """The sample as shipped (least-cost allocation, profile optimiser), written and recalculated."""
    folder = tmp_path_factory.mktemp("allocated")
    source = folder / "RV-40E-121.xlsx"
    shutil.copy(SAMPLE, source)
    before = digest(source)
    result = run(read_workbook(source))
    assert result.allocation is not None and result.allocation.status == "optimal"
    written = writer.write_results(result)
    values = recalculated_values(written.path, folder / "lo") if soffice_available() else None
    return dict(source=source, before=before, result=result, report=written, lo=values)


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    """The sample without allocation or profile, with the FIXTURE Monte Carlo parts."""
    folder = tmp_path_factory.mktemp("evaluated")
    source = folder / "evaluated.xlsx"
    shutil.copy(SAMPLE, source)
    set_settings(source, method="none", optimise_profile="no")
    result = run(read_workbook(source))
    assert result.allocation is None
    written = writer.write_results(result, document=fixture_document(result))
    return dict(source=source, result=result, report=written)


# --------------------------------------------------------------------------------------------
# names
# --------------------------------------------------------------------------------------------

def test_output_headers_never_read_as_input_columns():
    keys = [normalise(h) for h in writer.OUTPUT_COLUMNS]
    assert len(set(keys)) == len(keys)
    # the reader ignores unknown headers but would take these for input columns
    assert not set(keys) & set(COLUMNS_BY_KEY)
    assert normalise("Computed sensitivity [arcmin/mm]") == normalise(OUTPUT_SENSITIVITY)
    # the headers' variants are found again on a re-run (normalise drops a trailing bracket)
    for variant, header in (("Variance share [workbook bands]", OUTPUT_VARIANCE_SHARE),
                            ("Allocated lower (not allocated)", OUTPUT_ALLOCATED_LOWER),
                            ("At limit (binding)", OUTPUT_AT_LIMIT)):
        assert normalise(variant) == normalise(header)


# --------------------------------------------------------------------------------------------
# live formulas in LibreOffice
# --------------------------------------------------------------------------------------------

@needs_soffice
def test_live_allocation_formulas_equal_the_tools_numbers_in_libreoffice(allocated):
    result, written, lo = allocated["result"], allocated["report"], allocated["lo"]
    # independent: tolalloc.allocation verified the allocated stack itself (AllocationResult.achieved)
    achieved = result.allocation.achieved
    k = result.evaluation.rss_k
    expected = {"worst_case_min": achieved["worst_case_min"],
                "worst_case_max": achieved["worst_case_max"],
                "rss_mean": achieved["mean"], "rss_sigma": achieved["sigma"],
                "rss_min": achieved["mean"] - k * achieved["sigma"],
                "rss_max": achieved["mean"] + k * achieved["sigma"],
                "predicted_yield": achieved["predicted_yield"]}
    evaluation = analyse(result.allocated_stack, result.evaluation.lower_limit,
                         result.evaluation.upper_limit)
    expected["cp"] = evaluation.statistical["cp"]
    expected["cpk"] = evaluation.statistical["cpk"]
    assert set(written.live) == set(expected)
    for key, cell in written.live.items():
        assert cell[0] == "Allocation"
        assert close(written.cached[cell], expected[key]), key       # the cached value
        assert close(lo[cell], expected[key]), (key, lo[cell])        # LibreOffice's own value
    # every formula tolalloc wrote: LibreOffice recalculates its cached value (display formulas
    # such as a width change of -6e-10 differ by LibreOffice's rounding of near-equal differences)
    for cell, value in written.cached.items():
        if isinstance(value, float):
            assert close(lo[cell], value, absolute=1e-9), (cell, value, lo[cell])
        else:
            assert lo.get(cell, "") == value, cell


def band_row(written, sheet, identifier) -> int:
    workbook = openpyxl.load_workbook(written.path)
    table = written.table(sheet, "bands")
    ws = workbook[sheet]
    for r in range(table.header_row + 1, table.header_row + table.rows + 1):
        if ws.cell(row=r, column=table.first_column).value == identifier:
            return r
    raise AssertionError(identifier)


@needs_soffice
def test_editing_a_band_on_the_summary_updates_the_stack(evaluated, tmp_path):
    result, written = evaluated["result"], evaluated["report"]
    assert {cell[0] for cell in written.live.values()} == {"Summary"}
    # the cached values are the tool's numbers for the current bands
    e = result.evaluation
    current = {"worst_case_min": e.worst_case["total"][0], "worst_case_max": e.worst_case["total"][1],
               "rss_mean": e.rss_mean, "rss_sigma": e.rss_sigma, "rss_min": e.rss_min,
               "rss_max": e.rss_max, "cp": e.statistical["cp"], "cpk": e.statistical["cpk"],
               "predicted_yield": e.statistical["predicted_yield"]}
    for key, cell in written.live.items():
        assert close(written.cached[cell], current[key]), key

    # an engineer widens pin_hole_radius_error to 1 .. 6 um (was 1 .. 4) in the Summary band table
    table = written.table("Summary", "bands")
    row = band_row(written, "Summary", "pin_hole_radius_error")
    upper_column = table.first_column + table.columns.index("Upper")
    loaded = xlsxio.load_for_update(written.path, output_path=tmp_path / "edited.xlsx")
    loaded.workbook["Summary"].cell(row=row, column=upper_column).value = 6
    edited = tmp_path / "edited.xlsx"
    xlsxio.save_workbook(loaded.workbook, edited, cached_values=loaded.carried_cached_values())
    lo = recalculated_values(edited, tmp_path / "lo")

    # independent: tolalloc.stack.analyse on the stack with that band changed
    contributors = tuple(dataclasses.replace(c, upper=0.006) if c.id == "pin_hole_radius_error"
                         else c for c in result.stack.contributors)
    changed = analyse(dataclasses.replace(result.stack, contributors=contributors),
                      e.lower_limit, e.upper_limit)
    expected = {"worst_case_min": changed.worst_case["total"][0],
                "worst_case_max": changed.worst_case["total"][1],
                "rss_mean": changed.rss_mean, "rss_sigma": changed.rss_sigma,
                "rss_min": changed.rss_min, "rss_max": changed.rss_max,
                "cp": changed.statistical["cp"], "cpk": changed.statistical["cpk"],
                "predicted_yield": changed.statistical["predicted_yield"]}
    moved = {key for key in expected if not close(expected[key], current[key], rel=1e-6)}
    # raising the upper end of a positive-sensitivity row leaves only the worst-case min alone
    assert moved == set(expected) - {"worst_case_min"}
    for key, cell in written.live.items():
        assert close(lo[cell], expected[key]), (key, lo[cell], expected[key])
        if key in moved:  # control: LibreOffice recalculated rather than trusting the cache
            assert not close(lo[cell], current[key], rel=1e-6), key
    # the Yield sheet's display formulas (bin centre, share of samples) recalculate to their cache
    for cell, value in written.cached.items():
        if cell[0] == "Yield":
            assert close(lo[cell], value), cell


# --------------------------------------------------------------------------------------------
# result sheets
# --------------------------------------------------------------------------------------------

def test_pandas_reads_every_result_table(allocated, evaluated):
    for case in (allocated, evaluated):
        written = case["report"]
        assert written.tables
        for table in written.tables:
            frame = pd.read_excel(written.path, **table.read_excel_arguments())
            assert tuple(frame.columns) == table.columns, (table.sheet, table.name)
            assert len(frame) == table.rows, (table.sheet, table.name)
            assert table.header_row == writer.HEADER_ROW or table.name != "summary"
    # values as the tool computed them (cached values of formulas included)
    written, document = allocated["report"], report.to_dict(allocated["result"])
    summary = pd.read_excel(written.path, **written.table("Summary", "summary").read_excel_arguments())
    values = dict(zip(summary["Quantity"], summary["Value"]))
    # openpyxl stores floats with 16 significant digits: equal to about one part in 1e16
    assert values["Worst case min"] == pytest.approx(document["worst_case"]["min"], rel=1e-15)
    assert values["RSS sigma"] == pytest.approx(document["rss"]["sigma"], rel=1e-15)
    assert values["Status"] == "optimal" and values["Method"] == "least-cost"
    assert values["Input file"] == "RV-40E-121.xlsx"
    pareto = pd.read_excel(written.path, **written.table("Sensitivity", "pareto").read_excel_arguments())
    # shares sum to 1
    assert pareto["Cumulative share (workbook bands)"].iloc[-1] == pytest.approx(1.0, abs=1e-12)
    shares = list(pareto["Variance share (workbook bands, linearised)"])
    assert shares == sorted(shares, reverse=True)
    allocation = pd.read_excel(written.path,
                               **written.table("Allocation", "allocation").read_excel_arguments())
    rows = {r.id: r for r in allocated["result"].allocation.rows}
    for _, line in allocation.iterrows():
        # bands in the row's unit (um): the allocator's mm values / 1e-3
        assert line["New lower"] == pytest.approx(rows[line["ID"]].lower / 1e-3, rel=1e-12)
        assert line["Old upper"] == pytest.approx(rows[line["ID"]].old_upper / 1e-3, rel=1e-12)
    profile = pd.read_excel(written.path, **written.table("Profile", "clearance").read_excel_arguments())
    assert len(profile) == len(document["profile"]["phi"])
    assert profile["Phi [deg]"].iloc[-1] == pytest.approx(180.0)  # phi spans [0, pi]
    # FIXTURE Monte Carlo part: layout only
    written = evaluated["report"]
    histogram = pd.read_excel(written.path, **written.table("Yield", "histogram").read_excel_arguments())
    assert list(histogram["Count"]) == [5, 40, 300, 1500, 3000, 3000, 1500, 500, 130, 25]
    # window [0, 1]: bins [0, 0.2] .. [0.8, 1.0] inside, the rest outside
    assert list(histogram["In window"]) == ["no"] * 4 + ["yes"] * 5 + ["no"]
    assert histogram["Share"].sum() == pytest.approx(1.0)


def test_charts_are_written(allocated, evaluated):
    workbook = openpyxl.load_workbook(allocated["report"].path)
    assert len(workbook["Sensitivity"]._charts) == 1
    assert len(workbook["Profile"]._charts) == 1
    workbook = openpyxl.load_workbook(evaluated["report"].path)
    assert len(workbook["Yield"]._charts) == 1
    with zipfile.ZipFile(evaluated["report"].path) as archive:
        charts = [n for n in archive.namelist() if n.startswith("xl/charts/chart")]
    assert len(charts) == 2  # Yield histogram and Pareto


def test_sheets_follow_the_document(allocated, evaluated):
    document = report.to_dict(allocated["result"])
    assert "allocation" in document and "profile" in document
    expected = ("Summary", "Allocation") + (("Yield",) if "monte_carlo" in document else ()) \
        + ("Sensitivity", "Profile")
    assert allocated["report"].sheets == expected
    assert evaluated["report"].sheets == ("Summary", "Yield", "Sensitivity")
    workbook = openpyxl.load_workbook(evaluated["report"].path)
    assert workbook.sheetnames == ["Instructions", "Settings", "Contributors", "Summary", "Yield",
                                   "Sensitivity"]
    assert workbook.active.title == "Summary"
    summary = pd.read_excel(evaluated["report"].path,
                            **evaluated["report"].table("Summary", "summary").read_excel_arguments())
    sections = set(summary["Section"])
    assert {"Yield", "Exact", "Stagger", "Limits", "Worst case", "RSS", "Six sigma"} <= sections


# --------------------------------------------------------------------------------------------
# Contributors annotations
# --------------------------------------------------------------------------------------------

def test_contributors_annotations(allocated):
    result, written = allocated["result"], allocated["report"]
    document = report.to_dict(result)
    workbook = openpyxl.load_workbook(written.path)
    ws = workbook["Contributors"]
    headers = [c.value for c in ws[1]]
    # the user's table ends with the template's last column; the output starts right after it
    assert headers[TEMPLATE:] == list(written.output_columns)
    assert list(written.output_columns.values()) == [col(x) for x in
                                                     ("W", "X", "Y", "Z", "AA", "AB", "AC")]
    fills = {ws.cell(row=1, column=c).fill.fgColor.rgb for c in range(TEMPLATE + 1, TEMPLATE + 8)}
    assert fills == {"00548235"}
    top = sorted(document["contributors"], key=lambda c: c["variance_share"], reverse=True)[:3]
    # red: free rows on a process limit only (kept rows carry their reason instead)
    at_limit = {r.id for r in result.allocation.rows
                if not r.kept and r.at_limit in ("min-width", "envelope-lower", "envelope-upper")}
    kept = {r.id: r for r in result.allocation.rows if r.kept}
    assert at_limit and kept
    for contributor, entry in zip(result.stack.contributors, document["contributors"]):
        r = contributor.row
        assert ws[f"A{r}"].value == contributor.id
        assert ws[f"{col('W')}{r}"].value == pytest.approx(entry["sensitivity"], rel=1e-15)
        assert ws[f"{col('Y')}{r}"].value == pytest.approx(entry["variance_share"], rel=1e-15)
        band = next(b for b in result.allocation.rows if b.id == contributor.id)
        assert ws[f"{col('AA')}{r}"].value == pytest.approx(band.lower / 1e-3, rel=1e-12)  # um rows
        comment = ws[f"A{r}"].comment
        assert comment.author == "tolalloc" and comment.text.startswith("tolalloc result")
        assert f"{entry['sensitivity']:.4g}" in comment.text
        colour = ws[f"{col('Y')}{r}"].fill.fgColor.rgb
        assert (colour == "00F8CBAD") == (entry["id"] in {c["id"] for c in top})
        assert (ws[f"{col('AC')}{r}"].fill.fgColor.rgb == "00FFC7CE") == (contributor.id in at_limit)
        assert (ws[f"{col('AC')}{r}"].value or "") == band.at_limit
        if band.kept:  # e.g. root-term: "inside the stage-1 root term ..."
            assert f"not allocated: {band.reason}" in comment.text
    ranges = {str(cf.sqref) for cf in ws.conditional_formatting}
    assert {f"{col('Y')}2:{col('Y')}17", f"{col('Z')}2:{col('Z')}17"} <= ranges
    # the reader takes the annotated workbook for the same project
    again = read_workbook(written.path)
    assert again.contributors == tuple(dataclasses.replace(c) for c in result.project.contributors)
    assert again.settings == result.project.settings


def test_rerun_on_the_output_replaces_the_results(allocated, tmp_path):
    first = allocated["report"]
    # the engineer adds a comment of their own to an ID cell of the output
    annotated = tmp_path / "annotated.xlsx"
    loaded = xlsxio.load_for_update(first.path, output_path=annotated)
    loaded.workbook["Contributors"]["A3"].comment = Comment("check with supplier", "Engineer")
    xlsxio.save_workbook(loaded.workbook, annotated, cached_values=loaded.carried_cached_values())
    second = writer.write_results(run(read_workbook(annotated)), tmp_path / "again.xlsx")
    one, two = openpyxl.load_workbook(first.path), openpyxl.load_workbook(second.path)
    assert two.sheetnames == one.sheetnames
    headers = [c.value for c in two["Contributors"][1]]
    assert headers == [c.value for c in one["Contributors"][1]]
    assert len(headers) == len(set(headers))
    ws = two["Contributors"]
    assert len(ws.conditional_formatting) == len(one["Contributors"].conditional_formatting)
    assert (ws["A3"].comment.text, ws["A3"].comment.author) == ("check with supplier", "Engineer")
    # tolalloc's comment for that row moved to the first output cell; the others stay on the ID
    assert ws[f"{col('W')}3"].comment.text.startswith("tolalloc result")
    assert ws["A2"].comment.text == one["Contributors"]["A2"].comment.text
    # a third run straight after changes nothing in the layout
    third = writer.write_results(run(read_workbook(second.path)), tmp_path / "third.xlsx")
    assert openpyxl.load_workbook(third.path).sheetnames == one.sheetnames
    assert third.tables == second.tables


# --------------------------------------------------------------------------------------------
# the user's workbook survives
# --------------------------------------------------------------------------------------------

def rich_sample(path: Path) -> Path:
    """The sample plus what a user adds: sheets, formulas with cached values, styles, merged
    cells, comments, validation, a defined name, a chart."""
    shutil.copy(SAMPLE, path)
    loaded = xlsxio.load_for_update(path, output_path=path.with_name("scratch.xlsx"))
    workbook = loaded.workbook
    contributors = workbook["Contributors"]
    contributors["M4"] = "bore checked"
    contributors["M4"].font = Font(italic=True, color="FFC00000")
    contributors["M5"].fill = PatternFill("solid", fgColor="FFDDEBF7")
    contributors["M6"].border = Border(left=Side(style="thick"))
    contributors["M7"].alignment = Alignment(horizontal="right")
    contributors["L2"].comment = Comment("second source possible", "Engineer")
    notes = workbook.create_sheet("Budget")
    notes.append(["Item", "Cost", "Share"])
    notes.append(["pins", 12.5, "=B2/SUM(B2:B3)"])
    notes.append(["cycloid", 40, "=B3/SUM(B2:B3)"])
    notes["B4"] = "=SUM(B2:B3)"
    notes["B2"].number_format = "#,##0.00 €"
    notes.merge_cells("D1:F1")
    notes["D1"] = "Budget notes"
    notes["A1"].font = Font(bold=True, size=13)
    notes.column_dimensions["A"].width = 21.5
    validation = DataValidation(type="decimal", operator="between", formula1="0", formula2="100")
    notes.add_data_validation(validation)
    validation.add("B2:B3")
    workbook.defined_names["total_cost"] = DefinedName("total_cost", attr_text="Budget!$B$4")
    chart = BarChart()
    chart.add_data(Reference(notes, min_col=2, min_row=1, max_row=3), titles_from_data=True)
    notes.add_chart(chart, "H2")
    # cached values as Excel would have stored them
    cached = {("Budget", "C2"): 12.5 / 52.5, ("Budget", "C3"): 40 / 52.5, ("Budget", "B4"): 52.5}
    xlsxio.save_workbook(workbook, path, cached_values=cached)
    return path


def test_round_trip_keeps_the_users_workbook(tmp_path):
    source = rich_sample(tmp_path / "user.xlsx")
    before = digest(source)
    written = writer.write_results(run(read_workbook(source)))
    assert digest(source) == before
    original, result = openpyxl.load_workbook(source), openpyxl.load_workbook(written.path)
    output_letters = set(written.output_columns.values())
    for sheet in original.worksheets:
        copy_ = result[sheet.title]
        for row in sheet.iter_rows():
            for cell in row:
                if openpyxl.utils.get_column_letter(cell.column) in output_letters:
                    continue
                other = copy_[cell.coordinate]
                assert other.value == cell.value, (sheet.title, cell.coordinate)
                assert other.number_format == cell.number_format, (sheet.title, cell.coordinate)
                for part in ("font", "fill", "border", "alignment", "protection"):
                    assert copy.copy(getattr(other, part)) == copy.copy(getattr(cell, part)), \
                        (sheet.title, cell.coordinate, part)
                if cell.comment is not None and cell.comment.author != "tolalloc":
                    assert (other.comment.text, other.comment.author) == \
                        (cell.comment.text, cell.comment.author)
        assert sorted(map(str, copy_.merged_cells.ranges)) == sorted(map(str, sheet.merged_cells.ranges))
        widths = {k: d.width for k, d in copy_.column_dimensions.items() if k not in output_letters}
        assert widths == {k: d.width for k, d in sheet.column_dimensions.items()}
        assert [(v.type, v.formula1, v.formula2, str(v.sqref)) for v in copy_.data_validations.dataValidation] \
            == [(v.type, v.formula1, v.formula2, str(v.sqref)) for v in sheet.data_validations.dataValidation]
        assert len(copy_._charts) == len(sheet._charts)
    assert result.defined_names["total_cost"].attr_text == "Budget!$B$4"
    # the user's cached formula values are carried over
    carried = xlsxio.read_cached_values(written.path)
    assert carried[("Budget", "B4")] == 52.5 and carried[("Budget", "C2")] == 12.5 / 52.5
    assert len(result["Budget"]._charts) == 1
    assert written.losses == [m for m in written.losses if "chart" in m]  # only the re-written chart


def test_drawn_shape_is_reported_and_input_untouched(tmp_path):
    source = rich_sample(tmp_path / "shape.xlsx")
    with zipfile.ZipFile(source) as archive:
        members = {i.filename: archive.read(i.filename) for i in archive.infolist()}
    [drawing] = [n for n in members if n.startswith("xl/drawings/drawing") and n.endswith(".xml")]
    members[drawing] = members[drawing].replace(b"</wsDr>", SHAPE_ANCHOR.encode() + b"</wsDr>")
    assert SHAPE_ANCHOR.encode() in members[drawing]
    with zipfile.ZipFile(source, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    before = digest(source)
    written = writer.write_results(run(read_workbook(source)))
    assert digest(source) == before
    [shape] = [m for m in written.losses if "shape" in m]
    assert "Rounded Rectangle 1" in shape and "dropped" in shape
    summary = pd.read_excel(written.path, **written.table("Summary", "summary").read_excel_arguments())
    assert shape in set(summary.loc[summary["Section"] == "Notes", "Value"])
    assert shape in written.notes


def test_input_is_never_modified_and_foreign_files_are_kept(allocated, tmp_path):
    assert digest(allocated["source"]) == allocated["before"]
    result = allocated["result"]
    foreign = tmp_path / "foreign.xlsx"
    openpyxl.Workbook().save(foreign)
    kept = digest(foreign)
    with pytest.raises(OutputError, match="is not an output tolalloc wrote"):
        writer.write_results(result, foreign)
    assert digest(foreign) == kept
    written = writer.write_results(result, foreign, overwrite=True)
    assert written.path == foreign and "Summary" in openpyxl.load_workbook(foreign).sheetnames
    with pytest.raises(OutputError, match="never overwrites its input"):
        writer.write_results(result, allocated["source"])
    assert digest(allocated["source"]) == allocated["before"]


def test_in_place_keeps_a_backup(tmp_path):
    source = tmp_path / "inplace.xlsx"
    shutil.copy(SAMPLE, source)
    before = digest(source)
    written = writer.write_results(run(read_workbook(source)), in_place=True)
    assert written.path == source and written.backup == tmp_path / "inplace.xlsx.bak"
    assert digest(written.backup) == before
    assert "Summary" in openpyxl.load_workbook(source).sheetnames


@needs_soffice
def test_linear_stack_live_formulas_in_libreoffice(book, tmp_path):
    # a linear stack in mm with a shifted normal row (Cp 1.33, Cpk 1: mean off-centre, h != 1/2)
    # and a triangular row (f = 1/sqrt(24)); no root term, no model constant
    source = book("linear.xlsx",
                  settings=[("model", "linear"), ("upper_limit", 0.30), ("lower_limit", -0.25),
                            ("output_unit", "mm")],
                  contributors=[["ID", "Lower", "Upper", "Sensitivity", "Distribution", "Cp", "Cpk"],
                                ["housing", -0.05, 0.05, 1, "uniform", None, None],
                                ["shaft", -0.02, 0.04, -1, "normal", 1.33, 1.0],
                                ["spacer", 0.0, 0.10, 2, "triangular", None, None]])
    result = run(read_workbook(source))
    written = writer.write_results(result)
    assert {cell[0] for cell in written.live.values()} == {"Summary"}
    lo = recalculated_values(written.path, tmp_path / "lo")
    e = result.evaluation
    # worst case by hand: 1*[-0.05, 0.05] - 1*[-0.02, 0.04] + 2*[0, 0.10] = [-0.09, 0.27]
    expected = {"worst_case_min": -0.09, "worst_case_max": 0.27, "rss_mean": e.rss_mean,
                "rss_sigma": e.rss_sigma, "rss_min": e.rss_min, "rss_max": e.rss_max,
                "cp": e.statistical["cp"], "cpk": e.statistical["cpk"],
                "predicted_yield": e.statistical["predicted_yield"]}
    # sigma by hand: 0.1/sqrt(12), 0.06/(6*1.33), 2*0.1/sqrt(24) in quadrature
    assert e.rss_sigma == pytest.approx(math.sqrt((0.1 / math.sqrt(12)) ** 2 + (0.06 / 7.98) ** 2
                                                  + (0.2 / math.sqrt(24)) ** 2), rel=1e-12)
    for key, cell in written.live.items():
        assert close(written.cached[cell], expected[key]), key
        assert close(lo[cell], expected[key]), (key, lo[cell], expected[key])


def test_yields_near_one_are_not_shown_as_100_percent(tmp_path):
    from tolalloc.formatting import percent_format

    # four decimals, as the run summary and the verdicts (tolalloc.formatting): 0.9999996 at
    # four would read 100.0000 %, it needs five (99.99996 %); exactly 1 is 100 %
    assert percent_format(0.999996) == "0.0000%"
    assert percent_format(0.9999996) == "0.00000%"
    assert percent_format(0.99999996) == "0.000000%"
    assert percent_format(0.9982) == "0.0000%" and percent_format(1.0) == "0%"
    # the motor sample has no failure in its samples: the Summary says what that means
    source = SAMPLE.with_name("motor-assembly-gap.xlsx")
    copy = tmp_path / source.name
    copy.write_bytes(source.read_bytes())
    result = run(read_workbook(copy), RunOptions(samples=20000))
    assert result.monte_carlo.failures == 0
    written = writer.write_results(result)
    ws = openpyxl.load_workbook(written.path)["Summary"]
    row = next(r for r in ws.iter_rows() if r[1].value == "Monte Carlo yield")
    # Clopper-Pearson with no failure in n: low = 0.025^(1/n) = 0.99981558 for n = 20000
    statement = ("no failure in 20,000 samples: the yield is at least 99.9816 % (95 %), "
                 "not exactly 100 %")
    assert 0.025 ** (1 / 20000) == pytest.approx(0.99981558, abs=1e-8)
    assert row[4].value == f"workbook bands: {statement}"
    # the Yield sheet's caption says the same, not "yield 100.0000 %"
    caption = openpyxl.load_workbook(written.path)["Yield"]["A2"].value
    assert statement in caption and "100.0000" not in caption


# --------------------------------------------------------------------------------------------
# review fixes: stagger, bands named, infeasible and kept rows, layout for pandas
# --------------------------------------------------------------------------------------------

def summary_rows(written) -> dict[tuple[str, str], tuple]:
    """(section, quantity) -> (value, unit, note, number format) of the Summary table."""
    ws = openpyxl.load_workbook(written.path)["Summary"]
    table = written.table("Summary", "summary")
    rows = {}
    for r in range(table.header_row + 1, table.header_row + table.rows + 1):
        section, quantity, value, unit, note = (ws.cell(row=r, column=c).value for c in range(1, 6))
        rows[(section, quantity)] = (value, unit or "", note or "", ws.cell(row=r, column=3).number_format)
    return rows


@pytest.fixture(scope="module")
def staggered(tmp_path_factory):
    """The sample with a stagger angle of 0.1 arcmin, exact yield too, pin_radius_error locked."""
    folder = tmp_path_factory.mktemp("staggered")
    source = folder / "staggered.xlsx"
    shutil.copy(SAMPLE, source)
    set_settings(source, stagger_angle=0.1, yield_method="both", optimise_profile="no")
    workbook = openpyxl.load_workbook(source)
    for row in workbook["Contributors"].iter_rows(min_row=2):
        if row[0].value == "pin_radius_error":
            row[[c.header for c in COLUMNS].index("Locked")].value = "yes"
    workbook.save(source)
    result = run(read_workbook(source), RunOptions(samples=4000))
    assert result.allocation.status == "optimal" and result.monte_carlo.stagger is not None
    return dict(result=result, report=writer.write_results(result),
                document=report.to_dict(result))


@pytest.fixture(scope="module")
def infeasible(tmp_path_factory):
    """The sample with the window narrowed to [0, 0.3] arcmin: the allocation is infeasible."""
    folder = tmp_path_factory.mktemp("infeasible")
    source = folder / "infeasible.xlsx"
    shutil.copy(SAMPLE, source)
    set_settings(source, upper_limit=0.3, optimise_profile="no")
    result = run(read_workbook(source), RunOptions(samples=2000))
    assert result.allocation.status == "infeasible"
    return dict(result=result, report=writer.write_results(result),
                document=report.to_dict(result))


def test_stagger_rows_on_the_summary(staggered):
    # a non-zero stagger angle used to crash the writer (the preload percentiles are a dict)
    stagger = staggered["document"]["stagger"]
    rows = summary_rows(staggered["report"])
    assert rows[("Stagger", "Stagger angle")][:2] == (0.1, "arcmin")  # Settings stagger_angle
    value, unit, note, number_format = rows[("Stagger", "Yield with the stagger")]
    # the StaggerResult's own numbers (tolalloc.montecarlo), shown as a share
    assert value == pytest.approx(stagger["yield"], rel=1e-15)
    assert unit == "" and number_format.endswith("%")
    assert note.startswith("allocated bands")
    for key, label in (("mean", "Preload mean"), ("std", "Preload std"), ("max", "Preload max")):
        # openpyxl stores floats with 16 significant digits
        assert rows[("Stagger", label)][:2] == (pytest.approx(stagger["preload"][key], rel=1e-15),
                                                "arcmin")
    for key, label in (("fraction_preloaded", "Fraction preloaded"),
                       ("fraction_over_max_preload", "Fraction over max preload")):
        value, unit, _, number_format = rows[("Stagger", label)]
        assert value == pytest.approx(stagger["preload"][key], rel=1e-15) and 0 <= value <= 1
        assert unit == "" and number_format.endswith("%")  # shares, not arcmin
    # a stagger of 0.1' preloads some units: the control that these rows are not all zero
    assert stagger["preload"]["fraction_preloaded"] > 0
    assert not any(isinstance(v[0], dict) for v in rows.values())


def test_stagger_design_section(staggered):
    design = staggered["document"]["stagger_design"]
    rows = {q: v for (section, q), v in summary_rows(staggered["report"]).items()
            if section == "Stagger design"}
    assert rows["Design feasible"][0] == ("yes" if design["feasible"] else "no")
    for key, label in (("angle", "Design stagger angle"), ("fraction", "Design target fraction"),
                       ("preload_fraction", "Design preload fraction"),
                       ("max_preload", "Design max preload"),
                       ("clearance_removed", "Design clearance removed"),
                       ("preload_quantile", "Design preload quantile"),
                       ("preload_max", "Design preload max"),
                       ("over_max_preload", "Design over max preload"),
                       ("best_angle", "Design best angle"), ("best_fraction", "Design best fraction"),
                       ("samples", "Design samples"), ("message", "Design message")):
        expected = design[key]
        if isinstance(expected, float):
            expected = pytest.approx(expected, rel=1e-15)  # 16 significant digits in the file
        assert rows[label][0] == expected, label
    assert rows["Design stagger angle"][1] == "arcmin" and rows["Design target fraction"][0] == 0.9
    # the design's angle: q_0.9(dphi2) / 4, so exactly 0.9 of its samples lose the clearance
    assert design["clearance_removed"] == pytest.approx(0.9, abs=1 / design["samples"])


def test_summary_names_the_bands_of_each_number(allocated):
    result, written = allocated["result"], allocated["report"]
    rows = summary_rows(written)
    for (section, quantity), (_, _, note, _) in rows.items():
        if section in ("Mean", "Worst case", "RSS", "Modified RSS", "Six sigma") \
                and quantity != "Correction factor Cf":
            assert note.startswith("workbook bands"), (section, quantity)
        if section in ("Yield", "Allocated stack"):
            assert note.startswith("allocated bands"), (section, quantity)
    # the Allocated stack rows: allocation.achieved, and tolalloc.stack.analyse of the new bands
    achieved = result.allocation.achieved
    again = analyse(result.allocated_stack, result.evaluation.lower_limit,
                    result.evaluation.upper_limit)
    for key, label, independent in (
            ("worst_case_min", "Allocated worst case min", again.worst_case["total"][0]),
            ("worst_case_max", "Allocated worst case max", again.worst_case["total"][1]),
            ("mean", "Allocated RSS mean", again.rss_mean),
            ("sigma", "Allocated RSS sigma", again.rss_sigma)):
        value = rows[("Allocated stack", label)][0]
        assert value == pytest.approx(achieved[key], rel=1e-15)
        assert value == pytest.approx(independent, rel=1e-9)
    # control: the allocation changed the bands, so the two sections differ
    assert not close(rows[("Allocated stack", "Allocated RSS sigma")][0],
                     rows[("RSS", "RSS sigma")][0], rel=1e-3)


def test_sensitivity_shares_name_their_bands(allocated):
    written, document = allocated["report"], report.to_dict(allocated["result"])
    table = written.table("Sensitivity", "pareto")
    assert "Variance share (workbook bands, linearised)" in table.columns
    assert "Monte Carlo variance share (allocated bands)" in table.columns
    pareto = pd.read_excel(written.path, **table.read_excel_arguments())
    shares = document["monte_carlo"]["variance_share"]
    for _, line in pareto.iterrows():
        assert line["Monte Carlo variance share (allocated bands)"] == pytest.approx(
            shares[line["ID"]], rel=1e-15)
    ws = openpyxl.load_workbook(written.path)["Contributors"]
    assert "workbook bands" in ws["A2"].comment.text
    assert "Monte Carlo of the allocated bands" in ws["A2"].comment.text


def test_infeasible_allocation_is_not_shown_as_allocated(infeasible):
    result, written, document = infeasible["result"], infeasible["report"], infeasible["document"]
    workbook = openpyxl.load_workbook(written.path)
    ws = workbook["Contributors"]
    headers = [c.value for c in ws[1]][TEMPLATE:]
    assert headers[4:] == ["Allocated lower (not allocated)", "Allocated upper (not allocated)",
                           "At limit (binding)"]
    binding = {r.id: r.at_limit for r in result.allocation.rows}
    for contributor in result.stack.contributors:
        r = contributor.row
        assert ws[f"{col('AA')}{r}"].value == ws[f"{col('AB')}{r}"].value == "not allocated"
        assert (ws[f"{col('AC')}{r}"].value or "") == binding[contributor.id]
        text = ws[f"A{r}"].comment.text
        assert "Allocated band" not in text and "process limit" not in text
    assert "binding: min-width" in ws["A8"].comment.text  # pin_circle_radius_error
    sheet = workbook["Allocation"]
    assert sheet["A1"].value == "Tolerance allocation: infeasible"
    table = written.table("Allocation", "allocation")
    assert "New lower" not in table.columns and "Binding" in table.columns
    frame = pd.read_excel(written.path, **table.read_excel_arguments())
    for _, line in frame.iterrows():  # the workbook's bands, in um
        contributor = next(c for c in result.stack.contributors if c.id == line["ID"])
        assert line["Lower"] == pytest.approx(contributor.lower / 1e-3, rel=1e-12)
    live = written.table("Allocation", "live stack")
    title = sheet.cell(row=live.header_row - 1, column=live.first_column).value
    assert title.startswith("Stack of the current bands (allocation infeasible")
    # the live block evaluates the workbook bands: the tool's evaluation of them
    cell = written.live["worst_case_max"]
    assert written.cached[cell] == pytest.approx(document["worst_case"]["max"], rel=1e-12)
    rows = summary_rows(written)
    assert not any(section == "Allocated stack" for section, _ in rows)
    assert rows[("Yield", "Monte Carlo yield")][2].startswith("workbook bands")


def test_kept_and_locked_rows(staggered):
    result, written = staggered["result"], staggered["report"]
    table = written.table("Allocation", "allocation")
    frame = pd.read_excel(written.path, **table.read_excel_arguments()).fillna("")
    rows = {r.id: r for r in result.allocation.rows}
    for _, line in frame.iterrows():
        row = rows[line["ID"]]
        # Locked is the user's lock: only the row locked in the fixture
        assert line["Locked"] == ("yes" if line["ID"] == "pin_radius_error" else "no")
        assert line["At limit"] == row.at_limit
        assert line["Kept because"] == (row.reason if row.kept else "")
    kept = frame.set_index("ID")["Kept because"]
    assert kept["pin_radius_error"] == "locked by the user"
    assert kept["sun_base_pitch_error"].startswith("inside the stage-1 root term")
    assert kept["eccentricity_error"].startswith("zero sensitivity")
    sheet = openpyxl.load_workbook(written.path)["Allocation"]
    column = table.first_column + table.columns.index("At limit")
    for index, (_, line) in enumerate(frame.iterrows()):
        red = sheet.cell(row=table.header_row + 1 + index, column=column).fill.fgColor.rgb == "00FFC7CE"
        row = rows[line["ID"]]
        assert red == (not row.kept and row.at_limit in ("min-width", "envelope-lower",
                                                           "envelope-upper")), line["ID"]


def test_exact_yield_note_says_when_stage_1_is_linearised(staggered, book):
    assert staggered["document"]["exact"]["linearised"]  # the RV stack has a root term
    note = summary_rows(staggered["report"])[("Exact", "Exact yield")][2]
    assert note == "allocated bands: stage 1 linearised (can shift the yield)"
    # a linear stack: the exact yield is an independent check
    source = book("exact.xlsx",
                  settings=[("model", "linear"), ("upper_limit", 0.1), ("lower_limit", -0.1),
                            ("output_unit", "mm"), ("yield_method", "exact")],
                  contributors=[["ID", "Lower", "Upper", "Sensitivity"],
                                ["a", -0.05, 0.05, 1], ["b", -0.05, 0.05, 1]])
    written = writer.write_results(run(read_workbook(source)))
    note = summary_rows(written)[("Exact", "Exact yield")][2]
    assert note == "workbook bands: independent check of Monte Carlo (linear stack)"


def test_rerun_does_not_report_tolalloc_s_own_charts(allocated, tmp_path):
    first = allocated["report"]
    # control: detect_losses itself names the earlier result sheets' charts
    assert any(m.startswith("Sheet 'Yield'") for m in xlsxio.detect_losses(first.path))
    again = writer.write_results(run(read_workbook(first.path), RunOptions(samples=2000)),
                                 tmp_path / "again.xlsx")
    assert not any(m.startswith(f"Sheet '{t}'") for m in again.losses for t in writer.RESULT_SHEETS)
    assert not any("will be re-written" in n for n in again.notes)


def test_each_table_reads_with_header_4(allocated, evaluated):
    # pandas.read_excel(header=4) with no nrows: the live blocks sit beside, not under, the tables
    for case, sheet, name in ((allocated, "Allocation", "allocation"),
                              (evaluated, "Summary", "summary")):
        written = case["report"]
        frame = pd.read_excel(written.path, engine="openpyxl", sheet_name=sheet, header=writer.HEADER_ROW - 1)
        table = written.table(sheet, name)
        assert len(frame) == table.rows, sheet
        assert list(frame.columns[:len(table.columns)]) == list(table.columns)
    frame = pd.read_excel(allocated["report"].path, engine="openpyxl", sheet_name="Allocation", header=4)
    # RV stages as numbers (the catalogue's 3 stages)
    assert frame["Stage"].dtype.kind == "i" and set(frame["Stage"]) == {1, 2, 3}
    # each block prints on its own pages: the main table and the live block as two print areas
    sheet = openpyxl.load_workbook(allocated["report"].path)["Allocation"]
    live = allocated["report"].table("Allocation", "live stack")
    areas = sheet.print_area.replace("'Allocation'!", "").replace("$", "").split(",")
    assert areas[0].startswith("A1:") and areas[1].startswith(
        f"{openpyxl.utils.get_column_letter(live.first_column)}{live.header_row - 1}:")
    bands = evaluated["report"].table("Summary", "bands")
    frame = pd.read_excel(evaluated["report"].path, **bands.read_excel_arguments())
    assert frame["Stage"].dtype.kind == "i"


def test_sensitivity_source_columns_fit_their_text(allocated):
    written = allocated["report"]
    workbook = openpyxl.load_workbook(written.path)
    longest = max(len(c["sensitivity_source"]) for c in report.to_dict(allocated["result"])["contributors"])
    assert longest > 40  # "model (stage-1 root term, linearised at the RMS point)"
    ws = workbook["Contributors"]
    letter = written.output_columns[OUTPUT_SOURCE]
    assert ws.column_dimensions[letter].width >= longest
    table = written.table("Sensitivity", "pareto")
    letter = openpyxl.utils.get_column_letter(table.first_column + table.columns.index("Source"))
    assert workbook["Sensitivity"].column_dimensions[letter].width >= longest


# --------------------------------------------------------------------------------------------
# the Profile sheet of a Profile target sheet; column widths
# --------------------------------------------------------------------------------------------

def test_profile_target_sheet_gets_a_dense_curve(tmp_path):
    source = tmp_path / "target.xlsx"
    shutil.copy(SAMPLE, source)
    workbook = openpyxl.load_workbook(source)
    sheet = workbook.create_sheet("Profile target")
    sheet.append(["Phi", "Target"])
    degrees = [0, 30, 60, 90, 120, 150, 180]
    for phi in degrees:
        sheet.append([phi, 0.02 + 0.01 * math.sin(math.radians(phi))])
    workbook.save(source)
    result = run(read_workbook(source))
    document = report.to_dict(result)
    profile = document["profile"]
    assert len(profile["phi"]) == 7
    curve = profile["curve"]
    assert len(curve["phi"]) == len(curve["clearance"]) == 361
    # expected: the model itself at the optimum, from the sheet's geometry
    expected = rv.cycloid_clearance(np.array(curve["phi"]),
                                    result.project.geometry().shortening_coefficient,
                                    profile["equidistant_modification"],
                                    profile["shift_modification"])
    np.testing.assert_allclose(curve["clearance"], expected, rtol=1e-12, atol=1e-15)
    assert curve["phi"][0] == 0.0 and curve["phi"][-1] == pytest.approx(math.pi)

    written = writer.write_results(result, tmp_path / "out.xlsx", document=document)
    points = pd.read_excel(written.path, **written.table("Profile", "clearance").read_excel_arguments())
    assert list(points["Phi [deg]"]) == pytest.approx(degrees)  # the sheet's points
    dense = pd.read_excel(written.path, **written.table("Profile", "curve").read_excel_arguments())
    assert len(dense) == 361
    np.testing.assert_allclose(dense["Curve clearance [mm]"], expected, rtol=1e-12, atol=1e-15)
    # both tables beside each other, read with header=4 alone
    frame = pd.read_excel(written.path, engine="openpyxl", sheet_name="Profile", header=writer.HEADER_ROW - 1)
    assert {"Target [mm]", "Curve clearance [mm]"} <= set(frame.columns)
    charts = openpyxl.load_workbook(written.path)["Profile"]._charts
    assert len(charts) == 1 and len(charts[0].series) == 2
    line, markers = charts[0].series
    assert line.xVal.numRef.f == "'Profile'!$G$6:$G$366"       # curve phi [deg], 361 rows
    assert line.yVal.numRef.f == "'Profile'!$H$6:$H$366"
    assert line.marker.symbol is None   # written <symbol val="none"/>; openpyxl reads None
    assert line.spPr.ln.solidFill is not None and not line.spPr.ln.noFill
    assert markers.xVal.numRef.f == "'Profile'!$B$6:$B$12"     # the 7 target points
    assert markers.yVal.numRef.f == "'Profile'!$D$6:$D$12"
    assert markers.marker.symbol == "circle" and markers.spPr.ln.noFill


def test_narrow_columns_keep_their_declared_width(allocated):
    workbook = openpyxl.load_workbook(allocated["report"].path)
    widths = workbook["Sensitivity"].column_dimensions
    assert widths["A"].width == 6 and widths["C"].width == 7          # Rank, Stage (declared)
    table = allocated["report"].table("Allocation", "allocation")
    assert table.columns[1:3] == ("Stage", "Row unit")
    widths = workbook["Allocation"].column_dimensions
    assert (widths["B"].width, widths["C"].width) == (7, 6)


def test_tables_sharing_a_column_keep_the_wider_width():
    workbook = openpyxl.Workbook()
    ws = workbook.active
    book = Book()
    book.table(ws, "first", 5, 1, [Column("Wide", 20), Column("Narrow", 5)], [])
    book.table(ws, "second", 10, 1, [Column("Narrow", 4), Column("Wider", 9)], [])
    # column A: the first table's 20 is kept; column B: 9 beats the earlier 5
    assert (ws.column_dimensions["A"].width, ws.column_dimensions["B"].width) == (20, 9)
    ws.column_dimensions["D"].width = 30   # not set by a table of this book: replaced
    book.table(ws, "third", 15, 4, [Column("Third", 8)], [])
    assert ws.column_dimensions["D"].width == 8
    book.table(ws, "fourth", 20, 1, [Column("Alone", 3)], [], keep_wider=False)
    assert ws.column_dimensions["A"].width == 3
