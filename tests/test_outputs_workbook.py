"""The results workbook of a run with several outputs (tolalloc.writer.write_outputs_results,
``tolalloc run book.xlsx -o out.xlsx``): the roll-up and joint yield on the Summary, the joint
allocation's bands old -> new on the Allocation sheet, every number the JSON document's of
the same run; the input is never modified; LibreOffice opens it."""
import json
import math

import openpyxl
import pytest

from libreoffice import recalculated_values, soffice_available
from tolalloc.cli import main
from tolalloc.iotools import file_sha256
from tolalloc.sheets import HEADER_ROW
from tolalloc.writer.outputs import (BANDS_COLUMNS, JOINT_ALLOCATION_COLUMNS, JOINT_COLUMNS,
                                     NOT_COMPUTED, ROLLUP_COLUMNS, WINDOWS_COLUMNS)

#: the housing H enters the end play (H - S) and the seal gap (H - L); bands in mm
ROWS = [("H", -0.02, 0.02, 40.0, 1, 1), ("S", -0.03, 0.0, 39.9, -1, None),
        ("L", -0.01, 0.01, 0.0, None, -1)]
WINDOWS = {"end play": (0.08, 0.14), "seal gap": (39.985, 40.03)}


def outputs_book(book, method):
    settings = [("model", "linear"), ("output_unit", "mm"), ("samples", 20_000), ("seed", 5),
                ("yield_method", "both"), ("method", method)]
    rows = [["ID", "Lower", "Upper", "Nominal", "Distribution", "Sensitivity[end play]",
             "Sensitivity[seal gap]"]] + [[i, lo, hi, n, "normal", a, b]
                                          for i, lo, hi, n, a, b in ROWS]
    outputs = [["Name", "Lower limit", "Upper limit", "Yield target", "Unit"],
               ["end play", *WINDOWS["end play"], 0.9973, "mm"],
               ["seal gap", *WINDOWS["seal gap"], 0.9973, "mm"]]
    return book(f"{method}.xlsx", settings, rows, {"Outputs": outputs})


def run_both(book, tmp_path, capsys, method):
    """The JSON document of a run and the workbook the same run (same seed) writes."""
    path = outputs_book(book, method)
    before = file_sha256(path)
    assert main(["run", str(path), "--no-output", "--json"]) in (0, 3)
    document = json.loads(capsys.readouterr().out)
    out = tmp_path / f"{method}.results.xlsx"
    assert main(["run", str(path), "-o", str(out)]) in (0, 3)
    assert f"wrote {out}" in capsys.readouterr().out
    assert file_sha256(path) == before  # the input is never modified
    return document, out


def table(ws, top, columns, count):
    """The ``count`` rows below the header at ``top``, as dicts by header."""
    headers = [ws.cell(top, c).value for c in range(1, len(columns) + 1)]
    assert headers == [c.header for c in columns]
    return [dict(zip(headers, (ws.cell(r, c).value for c in range(1, len(columns) + 1))))
            for r in range(top + 1, top + 1 + count)]


def as_cell(value):
    return NOT_COMPUTED if value is None else value


class same:
    """The document's values as cells hold them: a number to 16 significant digits (what
    the saved workbook keeps), anything else exactly; in dicts, lists and tuples."""

    def __init__(self, expected):
        self.expected = expected

    def __eq__(self, actual):
        return _same(actual, self.expected)

    def __repr__(self):
        return repr(self.expected)


def _same(actual, expected):
    if isinstance(expected, dict):
        return (isinstance(actual, dict) and actual.keys() == expected.keys()
                and all(_same(actual[k], expected[k]) for k in expected))
    if isinstance(expected, (list, tuple)):
        return (isinstance(actual, (list, tuple)) and len(actual) == len(expected)
                and all(_same(a, e) for a, e in zip(actual, expected)))
    if isinstance(expected, float) and isinstance(actual, (int, float)):
        return math.isclose(actual, expected, rel_tol=1e-15, abs_tol=1e-300)
    return type(actual) is type(expected) and actual == expected


def test_rollup_sheet_holds_the_documents_numbers(book, tmp_path, capsys):
    document, out = run_both(book, tmp_path, capsys, "none")
    section = document["outputs"]
    wb = openpyxl.load_workbook(out)
    # no allocation; then each output's own run on its own sheets, numbered by its row on
    # the Outputs sheet (its allocation skipped: no Allocation sheet of its own either)
    assert wb.sheetnames == ["Settings", "Contributors", "Outputs", "Summary",
                             "Output 1 Summary", "Output 1 Yield", "Output 1 Sensitivity",
                             "Output 2 Summary", "Output 2 Yield", "Output 2 Sensitivity"]
    ws = wb["Summary"]
    assert wb.active.title == "Summary"
    rows = table(ws, HEADER_ROW, ROLLUP_COLUMNS, 2)
    # worst first: the seal gap fails on the workbook bands (test_outputs_run), the end play
    # passes
    assert [(r["Output"], r["Verdict as submitted"], r["Verdict allocated"]) for r in rows] == [
        ("seal gap", "fail", NOT_COMPUTED), ("end play", "pass", NOT_COMPUTED)]
    runs = {e["name"]: e["document"] for e in section["runs"]}
    for row, entry in zip(rows, section["rollup"]):
        single = runs[entry["name"]]
        mc, rss = single["monte_carlo"], single["rss"]
        assert row == same({
            "Output": entry["name"], "Verdict as submitted": entry["status"],
            "Verdict allocated": NOT_COMPUTED,
            "Lower limit": entry["lower_limit"], "Upper limit": entry["upper_limit"],
            "Unit": entry["unit"], "Worst case min": single["worst_case"]["min"],
            "Worst case max": single["worst_case"]["max"], "RSS mean": rss["mean"],
            "RSS sigma": rss["sigma"], "RSS min (mean - k sigma)": rss["min"],
            "RSS max (mean + k sigma)": rss["max"], "k": rss["k"],
            "Cpk": single["statistical"]["cpk"], "Monte Carlo yield": mc["yield"],
            "Yield 95 % low": mc["yield_ci95"][0], "Yield 95 % high": mc["yield_ci95"][1],
            "Samples": mc["samples"], "Exact yield": as_cell(single["exact"]["yield"]),
            "Outside in the joint run": entry["joint_failure"],
            "Number": 1 + [e["name"] for e in section["runs"]].index(entry["name"]),
            "Stage": None})   # a linear output has no stage (the RV model's have theirs)
    # the Outputs sheet lists the end play first (outputs_book)
    assert [(r["Output"], r["Number"]) for r in rows] == [("seal gap", 2), ("end play", 1)]
    # by hand, workbook bands, normal rows with sigma = width / 6: end play = H - S lies in
    # [39.98 - 39.9, 40.02 - 39.87] = [0.08, 0.15], sigma sqrt((0.04/6)^2 + (0.03/6)^2);
    # seal gap = H - L in [39.98 - 0.01, 40.02 + 0.01], sigma sqrt((0.04/6)^2 + (0.02/6)^2)
    end, seal = rows[1], rows[0]
    assert (end["Worst case min"], end["Worst case max"]) == pytest.approx((0.08, 0.15))
    assert end["RSS sigma"] == pytest.approx(math.hypot(0.04 / 6, 0.03 / 6))
    assert (seal["Worst case min"], seal["Worst case max"]) == pytest.approx((39.97, 40.03))
    assert seal["RSS sigma"] == pytest.approx(math.hypot(0.04 / 6, 0.02 / 6))
    joint_top = HEADER_ROW + 2 + 2
    joint = table(ws, joint_top, JOINT_COLUMNS, 2)
    mc, exact = section["joint"], section["joint_exact"]
    assert joint == same([
        {"Joint yield": "all outputs (monte-carlo)", "Yield": mc["yield"],
         "Interval low": mc["interval"][0], "Interval high": mc["interval"][1],
         "Confidence": mc["confidence"], "Samples": mc["samples"], "Fails most often": mc["worst"]},
        {"Joint yield": "all outputs (normal-exact)", "Yield": exact["yield"],
         "Interval low": NOT_COMPUTED, "Interval high": NOT_COMPUTED, "Confidence": NOT_COMPUTED,
         "Samples": NOT_COMPUTED, "Fails most often": exact["worst"]}])
    assert mc["worst"] == "seal gap"
    # every document warning is a note on the Summary
    texts = [ws.cell(r, 1).value for r in range(1, ws.max_row + 1)]
    for warning in document["warnings"]:
        assert f"Warning: {warning}" in texts
    # a second run replaces the first's sheets, never adds a 'Summary (tolalloc)'
    assert main(["run", str(out), "-o", str(tmp_path / "again.xlsx")]) == 0
    capsys.readouterr()
    assert openpyxl.load_workbook(tmp_path / "again.xlsx").sheetnames == wb.sheetnames


def test_allocation_sheet_shows_old_and_new_bands(book, tmp_path, capsys):
    document, out = run_both(book, tmp_path, capsys, "least-cost")
    allocation = document["outputs"]["allocation"]
    assert allocation["status"] == "optimal"
    wb = openpyxl.load_workbook(out)
    assert wb.sheetnames[3:6] == ["Summary", "Allocation", "Output 1 Summary"]
    ws = wb["Allocation"]
    bands = table(ws, HEADER_ROW, BANDS_COLUMNS, 3)
    # the old bands are the workbook's (mm), the new ones the document's
    assert [(b["ID"], b["Old lower [mm]"], b["Old upper [mm]"]) for b in bands] == [
        (i, lo, hi) for i, lo, hi, *_ in ROWS]
    for b, r in zip(bands, allocation["rows"]):
        assert (b["New lower [mm]"], b["New upper [mm]"], b["New width [mm]"], b["Cost"]) == same(
            (r["lower"], r["upper"], r["width"], r["cost"]))
        assert (b["At limit"] or "") == r["at_limit"]
    # by hand from the new bands: end play = (40 + H) - (39.9 + S), seal gap = (40 + H) - L,
    # each worst case inside its window
    new = {b["ID"]: (b["New lower [mm]"], b["New upper [mm]"]) for b in bands}
    end = (40 + new["H"][0] - 39.9 - new["S"][1], 40 + new["H"][1] - 39.9 - new["S"][0])
    seal = (40 + new["H"][0] - new["L"][1], 40 + new["H"][1] - new["L"][0])
    for (low, high), name in ((end, "end play"), (seal, "seal gap")):
        assert WINDOWS[name][0] - 1e-9 <= low and high <= WINDOWS[name][1] + 1e-9
    windows = table(ws, HEADER_ROW + 3 + 2, WINDOWS_COLUMNS, 2)
    assert windows == same([{"Output": o["name"], "Worst case min": o["worst_case_min"],
                        "Worst case max": o["worst_case_max"], "Mean": o["mean"],
                        "Sigma": o["sigma"], "Lower margin": o["lower_margin"],
                        "Upper margin": o["upper_margin"], "Binds": "yes" if o["binds"] else "no"}
                       for o in allocation["outputs"]])
    assert windows[0]["Worst case min"] == pytest.approx(end[0])
    assert windows[1]["Worst case max"] == pytest.approx(seal[1])
    # the roll-up's stack numbers are of the workbook bands as submitted (by hand, as in
    # test_rollup_sheet_holds_the_documents_numbers); the allocated ones are the Windows above
    rollup = table(wb["Summary"], HEADER_ROW, ROLLUP_COLUMNS, 2)
    assert {r["Output"]: (r["Worst case min"], r["Worst case max"]) for r in rollup} == {
        "end play": pytest.approx((0.08, 0.15)), "seal gap": pytest.approx((39.97, 40.03))}
    assert all(r["Verdict allocated"] in ("pass", "at-risk", "fail") for r in rollup)


def test_report_written_in_place_allowed(book, tmp_path, capsys):
    path = outputs_book(book, "none")
    assert main(["run", str(path), "--no-output", "--report", str(tmp_path / "r.html")]) == 0
    assert f"wrote {tmp_path / 'r.html'}" in capsys.readouterr().out
    assert 'data-rollup="1"' in (tmp_path / "r.html").read_text(encoding="utf-8")
    assert main(["run", str(path), "--in-place"]) == 0
    text = capsys.readouterr().out
    assert f"wrote {path} (backup " in text
    assert "Summary" in openpyxl.load_workbook(path).sheetnames


@pytest.mark.skipif(not soffice_available(), reason="LibreOffice (soffice) is not installed")
def test_libreoffice_opens_the_outputs_workbook(book, tmp_path, capsys):
    document, out = run_both(book, tmp_path, capsys, "least-cost")
    values = recalculated_values(out, tmp_path / "lo")
    first = document["outputs"]["rollup"][0]["name"]
    assert values[("Summary", f"A{HEADER_ROW + 1}")] == first
    new_lower = document["outputs"]["allocation"]["rows"][0]["lower"]
    assert values[("Allocation", f"D{HEADER_ROW + 1}")] == pytest.approx(new_lower, abs=1e-12)


def test_gearbox_sample_writes_its_results_workbook(tmp_path, capsys):
    from pathlib import Path

    from tolalloc.reader import read_workbook

    sample = Path(__file__).resolve().parents[1] / "samples" / "gearbox-end-play-and-seal-gap.xlsx"
    project = read_workbook(sample)
    # samples/build_samples.py GEARBOX_ROWS: the housing HSG enters both outputs
    assert [(o.name, o.lower_limit, o.upper_limit) for o in project.outputs] == [
        ("end play", 0.05, 0.40), ("seal gap", 0.30, 0.70)]
    ids = [c.id for c in project.contributors]
    assert dict(zip(ids, project.outputs[0].sensitivities)) == {
        "HSG": 1, "BRG1": -1, "BRG2": -1, "SPC": -1, "COV": 0, "SEAL": 0}
    assert dict(zip(ids, project.outputs[1].sensitivities)) == {
        "HSG": 1, "BRG1": 0, "BRG2": 0, "SPC": 0, "COV": -1, "SEAL": -1}
    out = tmp_path / "gearbox.results.xlsx"
    assert main(["run", str(sample), "-o", str(out), "--samples", "4000"]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    wb = openpyxl.load_workbook(out)
    assert wb.sheetnames[-10:] == ["Summary", "Allocation"] + [
        f"Output {n} {sheet}" for n in (1, 2)
        for sheet in ("Summary", "Allocation", "Yield", "Sensitivity")]
    bands = table(wb["Allocation"], HEADER_ROW, BANDS_COLUMNS, len(ids))
    assert [b["ID"] for b in bands] == ids


def test_an_infeasible_joint_allocation_allocates_nothing(book, tmp_path, capsys):
    # min width 0.01 on H and S: the end play H - S is at least 0.02 wide in the worst case,
    # wider than its window [0.10, 0.105] (0.005): no allocation can meet it
    settings = [("model", "linear"), ("output_unit", "mm"), ("samples", 4000), ("seed", 5),
                ("method", "least-cost")]
    rows = [["ID", "Lower", "Upper", "Nominal", "Distribution", "Min width",
             "Sensitivity[end play]", "Sensitivity[seal gap]"]] + [
        [i, lo, hi, n, "normal", 0.01, a, b] for i, lo, hi, n, a, b in ROWS]
    outputs = [["Name", "Lower limit", "Upper limit", "Yield target", "Unit"],
               ["end play", 0.10, 0.105, 0.9973, "mm"],
               ["seal gap", *WINDOWS["seal gap"], 0.9973, "mm"]]
    path = book("tight.xlsx", settings, rows, {"Outputs": outputs})
    out = tmp_path / "tight.results.xlsx"
    assert main(["run", str(path), "-o", str(out)]) == 3  # infeasible allocation
    capsys.readouterr()
    ws = openpyxl.load_workbook(out)["Allocation"]
    assert ws["A1"].value == "Joint least-cost allocation (worst-case): infeasible"
    assert "no band is new ('not allocated'), and every output was run on the workbook's" \
        in ws["A2"].value
    bands = table(ws, HEADER_ROW, BANDS_COLUMNS, 3)
    assert [(b["ID"], b["Old lower [mm]"], b["Old upper [mm]"], b["New lower [mm]"],
             b["New upper [mm]"]) for b in bands] == [
        (i, lo, hi, "not allocated", "not allocated") for i, lo, hi, *_ in ROWS]
    # no windows table of bands not allocated: the allocation's own quantities follow the bands
    quantities = table(ws, HEADER_ROW + 5, JOINT_ALLOCATION_COLUMNS, 3)
    assert [(q["Joint allocation"], q["Value"]) for q in quantities] == [
        ("Method", "least-cost"), ("Criterion", "worst-case"), ("Status", "infeasible")]


def test_the_joint_verdict_is_on_the_summary(tmp_path, capsys):
    from pathlib import Path

    sample = Path(__file__).resolve().parents[1] / "samples" / "gearbox-end-play-and-seal-gap.xlsx"
    out = tmp_path / "gearbox.results.xlsx"
    assert main(["run", str(sample), "-o", str(out), "--samples", "4000", "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    verdict = document["outputs"]["joint_verdict"]   # the sample's joint_yield_target 99.73 %
    texts = [c.value for row in openpyxl.load_workbook(out)["Summary"].iter_rows()
             for c in row if isinstance(c.value, str)]
    heading = texts.index(f"Joint verdict: {verdict['status'].upper()}")
    reason = verdict["reason"][:1].upper() + verdict["reason"][1:]
    assert texts[heading + 1] == " ".join([reason, *verdict["actions"]])


@pytest.mark.skipif(not soffice_available(), reason="LibreOffice (soffice) is not installed")
def test_libreoffice_recalculates_each_outputs_own_sheets(book, tmp_path):
    from tolalloc import api

    path = outputs_book(book, "least-cost")
    result = api.load(path).run_outputs()
    written = result.write(tmp_path / "out.xlsx")
    document = result.to_dict()
    values = recalculated_values(written.path, tmp_path / "lo")
    # each output's own sheets hold live formulas (its Allocation's stack of the new bands):
    # LibreOffice recalculates every one to the value tolalloc cached
    own = {cell: value for cell, value in written.cached.items()
           if cell[0].startswith("Output ")}
    assert {cell[0] for cell in own} >= {"Output 1 Allocation", "Output 2 Allocation"}
    for cell, value in own.items():
        if isinstance(value, float):
            assert values[cell] == pytest.approx(value, rel=1e-9, abs=1e-9), cell
        else:
            assert values.get(cell, "") == value, cell
    # the last live stack written is output 2's (the seal gap = H - L) on the new bands: by
    # hand from the new bands of the joint Bands table, as in test_allocation_sheet_...
    bands = {r["id"]: (r["lower"], r["upper"]) for r in document["outputs"]["allocation"]["rows"]}
    cell = written.live["worst_case_max"]
    assert cell[0] == "Output 2 Allocation"
    assert values[cell] == pytest.approx(40 + bands["H"][1] - bands["L"][0], rel=1e-12)
    # the joint Windows table and Joint allocation quantities as LibreOffice reads them
    seal = document["outputs"]["allocation"]["outputs"][1]
    assert seal["name"] == "seal gap"
    windows_row = HEADER_ROW + 3 + 2 + 2   # the Windows header, then end play, seal gap
    assert values[("Allocation", f"C{windows_row}")] == pytest.approx(seal["worst_case_max"],
                                                                     rel=1e-12)
    # the joint allocation's quantities follow the windows: Method first
    top = windows_row + 2
    assert values[("Allocation", f"A{top + 1}")] == "Method"
    assert values[("Allocation", f"B{top + 1}")] == document["outputs"]["allocation"]["method"]
