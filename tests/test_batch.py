"""tolalloc.batch: many workbooks or supplier builds at once, in parallel, into one summary.

The expected numbers are each input's own document (its STEM.json, and for whole workbooks
the file's own `tolalloc run --json`), the reader's own problems for a bad file, and the
same batch run on one process, on a process pool and on a local Dask cluster.
"""
from __future__ import annotations

import csv
import hashlib
import json
import shutil
import sys
from concurrent.futures import Executor, Future
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import openpyxl
import pandas as pd
import pytest

import tolalloc.pipeline
from tolalloc import cli
from tolalloc.batch import (CAPABILITY_COLUMNS, CAPABILITY_SHEET, CONSOLIDATED_COLUMNS,
                            CONSOLIDATED_SHEET, CPK_COLUMNS, CPK_SHEET, HISTOGRAM_COLUMNS,
                            HISTOGRAM_SHEET, PROBLEMS_SHEET,
                            SOURCE_COLUMNS, SOURCES_SHEET, check_output_folder, derive_seed,
                            run_batch, summary as batch_summary, write_batch_summary,
                            write_summary_files)
from tolalloc.errors import InputError, OutputError, WorkbookError
from tolalloc.montecarlo import CHUNK, simulate
from tolalloc.parallel import open_executor
from tolalloc.pipeline import RunOptions
from tolalloc.project import build_stack
from tolalloc.reader import read_workbook
from tolalloc.files import is_tolalloc_output

from conftest import LINEAR_SETTINGS, RV_GEOMETRY, write_book
from libreoffice import recalculated_values, soffice_available, to_pdf

ROOT = Path(__file__).resolve().parents[1]
SUPPLIERS = sorted((ROOT / "samples" / "suppliers").glob("*.xlsx"))
BASE_SET = ROOT / "samples" / "suppliers" / "base"
DESIGN = BASE_SET / "RV-40E-121-design.xlsx"
HEADER = 4  # pandas header= for the tables' header row 5
SAMPLES = 4000

#: a supplier sheet with two bad cells: a swapped band and a band end that is not a number
BAD_ROWS = [["ID", "Lower", "Upper", "Unit", "Supplier"],
            ["pin_radius_error", 2, -2, "um", "Supplier D"],
            ["pin_hole_radius_error", "abc", 4, "um", "Supplier D"]]
#: an OLE2 container holding an encrypted OOXML package (what Excel writes with a password)
ENCRYPTED = (b"\xd0\xcf\x11\xe0\xa1\xb1\x1a\xe1" + b"\x00" * 504
             + "EncryptionInfo".encode("utf-16-le") + b"\x00" * 1024)


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _bad_inputs(folder: Path) -> dict[str, Path]:
    """Files that cannot be read, each for its own reason."""
    folder.mkdir(parents=True, exist_ok=True)
    files = {"text in numeric cells": write_book(folder / "supplier-D.xlsx", RV_GEOMETRY,
                                                 BAD_ROWS),
             "wrong headers": write_book(folder / "headers.xlsx", RV_GEOMETRY,
                                         [["Part", "Colour"], ["pin", "blue"]]),
             "corrupt zip": folder / "corrupt.xlsx", "encrypted": folder / "locked.xlsx",
             "empty": folder / "empty.xlsx"}
    files["corrupt zip"].write_bytes(b"PK\x03\x04" + b"\x13" * 200)
    files["encrypted"].write_bytes(ENCRYPTED)
    files["empty"].write_bytes(b"")
    return files


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """The three supplier samples and five unreadable files, run into an output folder."""
    folder = tmp_path_factory.mktemp("whole")
    inputs = folder / "inputs"
    inputs.mkdir()
    for sample in SUPPLIERS:
        shutil.copy(sample, inputs / sample.name)
    bad = _bad_inputs(inputs)
    digests = {p: _digest(p) for p in inputs.iterdir()}
    out = folder / "out"
    result = run_batch([inputs], RunOptions(samples=SAMPLES), output=out)
    written = write_summary_files(result, out)
    return {"result": result, "out": out, "inputs": inputs, "bad": bad, "digests": digests,
            "written": written}


@pytest.fixture(scope="module")
def builds(tmp_path_factory):
    """The base design, its three supplier sheets and a combination, with measurements."""
    out = tmp_path_factory.mktemp("builds") / "out"
    result = run_batch([BASE_SET], RunOptions(samples=SAMPLES), base=DESIGN,
                       combine=[f"{BASE_SET / 'pins-acme.xlsx'}+{BASE_SET / 'wheels-kurz.csv'}"],
                       output=out, replicates=40)
    write_summary_files(result, out)
    return {"result": result, "out": out}


def _documents(out: Path, result) -> dict[str, dict]:
    return {e.name: json.loads((out / f"{e.stem}.json").read_text(encoding="utf-8"))
            for e in result.entries if e.ok}


# ---------------------------------------------------------------------------------------------
# good, bad and partial inputs
# ---------------------------------------------------------------------------------------------

def test_bad_inputs_are_recorded_and_the_batch_goes_on(whole):
    result = whole["result"]
    status = {e.name: e.status for e in result.entries}
    assert status == {**{p.name: "ok" for p in SUPPLIERS},
                      **{p.name: "input error" for p in whole["bad"].values()}}
    assert result.exit_code == 2
    problems = {e.name: e.problems for e in result.entries}
    # each as `tolalloc check` reports it (the reader's own problems, all of them)
    for path in whole["bad"].values():
        with pytest.raises(WorkbookError) as raised:
            read_workbook(path)
        assert problems[path.name] == tuple(raised.value.problems), path.name
    assert len(problems["supplier-D.xlsx"]) == 2
    assert "encrypted (password-protected)" in problems["locked.xlsx"][0]
    assert "empty (0 bytes)" in problems["empty.xlsx"][0]
    assert "damaged or incomplete" in problems["corrupt.xlsx"][0]
    # nothing written for them, everything for the good ones
    names = {p.name for p in whole["out"].iterdir()}
    for sample in SUPPLIERS:
        assert {f"{sample.stem}.results.xlsx", f"{sample.stem}.json"} <= names
    assert not any(n.startswith(("corrupt", "locked", "empty", "headers", "supplier-D"))
                   for n in names)
    table = pd.read_excel(whole["out"] / "summary.xlsx", sheet_name=PROBLEMS_SHEET,
                          header=HEADER, engine="openpyxl")
    assert len(table) == sum(len(p) for n, p in problems.items() if status[n] != "ok")


def test_inputs_are_untouched_and_outputs_marked(whole):
    assert {p: _digest(p) for p in whole["digests"]} == whole["digests"]
    for path in whole["written"][:1] + sorted(whole["out"].glob("*.results.xlsx")):
        assert is_tolalloc_output(path)


def test_whole_workbooks_equal_their_own_run(whole, capsys):
    documents = _documents(whole["out"], whole["result"])
    for sample in SUPPLIERS:
        capsys.readouterr()
        assert cli.main(["run", str(sample), "--json", "--no-output", "--samples",
                         str(SAMPLES)]) == 0
        own = json.loads(capsys.readouterr().out)
        batch = documents[sample.name]
        for key in ("monte_carlo", "worst_case", "rss", "statistical", "verdict", "seed"):
            assert batch[key] == own[key], key
        assert batch["seed"] == int(sample.stem[-1], 16) + 3991  # 4001, 4002, 4003


def test_partial_supplier_sheets_on_the_base(builds):
    result = builds["result"]
    entries = {e.name: e for e in result.entries}
    assert set(entries) == {"pins-acme.xlsx", "wheels-kurz.csv", "wheels-lotus.xlsx",
                            "pins-acme.xlsx+wheels-kurz.csv"}
    assert all(e.ok for e in entries.values()) and result.exit_code == 0
    assert [s.path.name for s in result.skipped] == ["RV-40E-121-design.xlsx"]
    assert result.skipped[0].reason == "the base design (--base)"
    documents = _documents(builds["out"], result)
    acme = documents["pins-acme.xlsx"]
    rows = {r["id"]: r for r in acme["build"]["rows"]}
    assert {k for k, r in rows.items() if r["from"] == "pins-acme.xlsx"} == {
        "pin_circle_radius_error", "pin_hole_position_error", "pin_hole_radius_error",
        "pin_radius_error"}
    assert rows["pin_radius_error"]["cell"] == "Contributors!A5"
    assert len(acme["build"]["uncovered"]) == 12
    # the measurements beside it were found by their name and carried into the document
    assert [f["path"] for f in acme["measured"]["files"]] == [
        str(BASE_SET / "pins-acme.measured.csv")]
    assert [r["id"] for r in acme["measured"]["rows"]] == ["pin_hole_radius_error",
                                                           "pin_radius_error"]
    combined = documents["pins-acme.xlsx+wheels-kurz.csv"]
    origins = {r["from"] for r in combined["build"]["rows"]}
    assert origins == {"base", "pins-acme.xlsx", "wheels-kurz.csv"}
    assert [f["role"] for f in combined["batch"]["files"]] == [
        "base", "supplier", "supplier", "measurements"]
    # the results workbook of a build is the base with the supplier's bands and sources
    ws = openpyxl.load_workbook(builds["out"] / "pins-acme.results.xlsx")["Contributors"]
    header = [c.value for c in ws[1]]
    row = {h: c.value for h, c in zip(header, ws[11])}
    assert row["ID"] == "pin_radius_error" and (row["Lower"], row["Upper"]) == (-1.6, -0.4)
    assert row["Taken from"] == "pins-acme.xlsx, Contributors!A5"
    lotus = documents["wheels-lotus.xlsx"]
    assert {r["id"]: r["how"] for r in lotus["build"]["rows"] if r["from"] != "base"} == {
        "cycloid_pitch_error": "balloon", "cycloid_runout": "balloon",
        "shift_modification_error": "balloon", "equidistant_modification_error": "balloon"}


def test_a_supplier_row_the_base_lacks_fails_that_input_only(tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    shutil.copy(BASE_SET / "wheels-kurz.csv", inputs)
    (inputs / "stranger.csv").write_text("ID,Lower,Upper,Unit\nspindle_error,-1,1,um\n",
                                         encoding="utf-8")
    result = run_batch([inputs], RunOptions(samples=2000), base=DESIGN, replicates=0)
    entries = {e.name: e for e in result.entries}
    assert entries["wheels-kurz.csv"].ok
    (problem,) = entries["stranger.csv"].problems
    assert problem.startswith("[stranger.csv]Contributors!A2: 'spindle_error' is not a row of "
                              "the base design RV-40E-121-design.xlsx")
    assert result.exit_code == 2
    # a bad base stops the batch before any input runs
    with pytest.raises(WorkbookError):
        run_batch([inputs], base=inputs / "stranger.csv")


# ---------------------------------------------------------------------------------------------
# the summary, cell by cell
# ---------------------------------------------------------------------------------------------

def _top(document: dict) -> list[str]:
    shares = document["monte_carlo"]["variance_share"]
    makers = {c["id"]: c.get("supplier") for c in document["contributors"]}
    ranked = sorted(shares, key=lambda k: -shares[k])[:3]
    return [f"{k} ({makers[k]}) {shares[k]:.1%}" if makers[k] else f"{k} {shares[k]:.1%}"
            for k in ranked]


def _expected(document: dict, name: str, kind: str, out: Path) -> dict:
    """The Consolidated cells of one input, from its own document."""
    # the as-toleranced figures are the design as submitted, as its verdict
    mc = document.get("submitted_monte_carlo") or document["monte_carlo"]
    verdict = document["verdict"]
    measured = document.get("as_measured") or {}
    rows = (document.get("measured") or {}).get("rows")
    expected = {
        "File": name, "Kind": kind, "Status": "ok", "Verdict": verdict["status"].upper(),
        "Yield": mc["yield"], "Yield 95 % low": mc["yield_ci95"][0],
        "Yield 95 % high": mc["yield_ci95"][1], "ppm below": mc["below_lower"] * 1e6,
        "ppm above": mc["above_upper"] * 1e6, "Worst-case min": document["worst_case"]["min"],
        "Worst-case max": document["worst_case"]["max"], "Mean": mc["mean"], "Sigma": mc["std"],
        "Allocation": document["allocation"]["status"], "Verdict reason": verdict["reason"],
        "Model": document["model"], "Unit": document["unit"],
        "Lower limit": document["limits"]["lower"], "Upper limit": document["limits"]["upper"],
        "Nominal": document["nominal"]["total"], "RSS min": document["rss"]["min"],
        "RSS max": document["rss"]["max"], "Yield bands": mc["bands"],
        "Samples": mc["samples"], "Seed": document["seed"],
        "Results workbook": f"{Path(document['output']).name}",
        "JSON document": f"{Path(document['output']).name[:-len('.results.xlsx')]}.json",
        "Path": document["input"]}
    for k, text in enumerate(_top(document), start=1):
        expected[f"Top contributor {k}"] = text
    if rows is not None:  # the lower end of the Cpk interval under the target 1.33
        expected["Rows below Cpk target"] = sum(r["cpk_ci95"][0] < 1.33 for r in rows)
    if measured:
        expected.update({"As-measured yield": measured["yield"],
                         "As-measured 95 % low": measured["yield_ci95"][0],
                         "As-measured 95 % high": measured["yield_ci95"][1],
                         "As-measured ppm below": measured["below_lower"] * 1e6,
                         "As-measured ppm above": measured["above_upper"] * 1e6})
    if "build" in document:
        expected["Base rows kept"] = sum(r["from"] == "base" for r in document["build"]["rows"])
        expected["Supplier"] = ", ".join(f["supplier"] for f in document["build"]["files"])
    return expected


@pytest.mark.parametrize("which", ["whole", "builds"])
def test_summary_cells_equal_each_inputs_document(which, whole, builds):
    run = {"whole": whole, "builds": builds}[which]
    result, out = run["result"], run["out"]
    documents = _documents(out, result)
    ws = openpyxl.load_workbook(out / "summary.xlsx")[CONSOLIDATED_SHEET]
    header = [c.value for c in ws[HEADER + 1]]
    assert tuple(header) == CONSOLIDATED_COLUMNS
    rows = [dict(zip(header, (c.value for c in r))) for r in ws.iter_rows(min_row=HEADER + 2)
            if r[0].value is not None]
    assert len(rows) == len(result.entries)
    kinds = {e.name: e.kind for e in result.entries}
    for row in rows:
        if row["Status"] != "ok":
            continue
        expected = _expected(documents[row["File"]], row["File"], kinds[row["File"]], out)
        for key, value in expected.items():
            if isinstance(value, float):
                # openpyxl stores floats to 15-16 significant digits (Excel's precision is 15)
                assert row[key] == pytest.approx(value, rel=1e-14, abs=1e-300), key
            else:
                assert row[key] == value, key
    # worst yield first; inputs without a yield (failed) after them
    yields = [r["Yield"] for r in rows]
    known = [y for y in yields if y is not None]
    assert known == sorted(known) and yields[:len(known)] == known
    # the same table as CSV and JSON
    with open(out / "summary.csv", encoding="utf-8-sig", newline="") as stream:
        lines = list(csv.reader(stream))
    assert tuple(lines[0]) == CONSOLIDATED_COLUMNS
    document = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert document["table"]["columns"] == list(CONSOLIDATED_COLUMNS)
    for line, row, listed in zip(lines[1:], rows, document["table"]["rows"]):
        for key, text, value in zip(CONSOLIDATED_COLUMNS, line, listed):
            cell = row[key]
            if cell is None:
                assert text == "" and value is None, key
            elif isinstance(cell, (int, float)):
                assert float(text) == pytest.approx(cell, rel=1e-14) and value == \
                    pytest.approx(cell, rel=1e-14), key
            else:
                assert text == cell == value, key


def test_capability_cpk_and_sources_sheets(builds):
    result, out = builds["result"], builds["out"]
    documents = _documents(out, result)
    path = out / "summary.xlsx"
    cpk = pd.read_excel(path, sheet_name=CPK_SHEET, header=HEADER, engine="openpyxl")
    assert list(cpk.columns) == list(CPK_COLUMNS)
    expected = sorted((name, r["id"], r["supplier"]) for name, d in documents.items()
                      for r in (d.get("measured") or {}).get("rows", [])
                      if r["cpk_ci95"][0] < 1.33)
    assert sorted(zip(cpk["File"], cpk["Row"], cpk["Made by"])) == expected
    # the pins Acme made (25 parts): Cpk about 1.07, its lower bound far under 1.33
    assert ("pins-acme.xlsx", "pin_radius_error", "Acme Pins") in expected
    capability = pd.read_excel(path, sheet_name=CAPABILITY_SHEET, header=HEADER, engine="openpyxl")
    assert list(capability.columns) == list(CAPABILITY_COLUMNS)
    for _, row in capability.iterrows():
        measured = {r["id"]: r for r in documents[row["File"]]["measured"]["rows"]}[row["Row"]]
        assert (row["n"], row["Cpk"], row["Cpk 95 % low"], row["Ppk"]) == pytest.approx(
            (measured["n"], measured["cpk"], measured["cpk_ci95"][0], measured["ppk"]),
            rel=1e-14)
        assert row["Below target"] == ("yes" if measured["cpk_ci95"][0] < 1.33 else "no")
    sources = pd.read_excel(path, sheet_name=SOURCES_SHEET, header=HEADER, engine="openpyxl")
    assert list(sources.columns) == list(SOURCE_COLUMNS)
    assert len(sources) == 16 * len(result.entries)
    kept = sources[sources["From"] == "base"]
    assert set(kept["File"]) == {e.name for e in result.entries}


def test_summary_chart_compares_the_yields_with_their_intervals(builds):
    ws = openpyxl.load_workbook(builds["out"] / "summary.xlsx")[CONSOLIDATED_SHEET]
    (chart,) = ws._charts

    def columns(series):
        return [ws[s.tx.strRef.f.split("!")[1].replace("$", "")].value for s in series]

    # bars: the yield as toleranced and as measured; markers: their intervals' ends
    assert columns(chart.series) == ["Yield", "As-measured yield"]
    assert columns(chart._charts[1].series) == ["Yield 95 % low", "Yield 95 % high",
                                                "As-measured 95 % low", "As-measured 95 % high"]
    rows = len([e for e in builds["result"].entries if e.yield_ is not None])
    assert chart.series[0].val.numRef.f.endswith(f"$F$6:$F${5 + rows}")


def test_histograms_sheet_carries_each_documents_histogram(whole):
    result, out = whole["result"], whole["out"]
    documents = _documents(out, result)
    table = pd.read_excel(out / "summary.xlsx", sheet_name=HISTOGRAM_SHEET, header=HEADER,
                          engine="openpyxl")
    assert list(table.columns) == list(HISTOGRAM_COLUMNS)
    for name, document in documents.items():
        mc = document["monte_carlo"]
        mine = table[table["Histogram file"] == name]
        edges, counts = mc["histogram"]["edges"], mc["histogram"]["counts"]
        assert list(mine["Bin lower"]) == pytest.approx(edges[:-1], rel=1e-14, abs=0)
        assert list(mine["Bin upper"]) == pytest.approx(edges[1:], rel=1e-14, abs=0)
        assert list(mine["Count"]) == counts and set(mine["Samples"]) == {mc["samples"]}
        # the bins span [min, max] of the samples: a density histogram of area 1
        assert sum(counts) == mc["samples"]
        area = (mine["Density"] * (mine["Bin upper"] - mine["Bin lower"])).sum()
        assert area == pytest.approx(1.0, rel=1e-12)


def test_summary_opens_in_libreoffice_and_its_formulas_recalculate(whole, tmp_path):
    if not soffice_available():
        pytest.skip("LibreOffice (soffice) is not installed")
    path = whole["out"] / "summary.xlsx"
    pdf = to_pdf(path, tmp_path / "pdf")
    assert pdf.read_bytes().startswith(b"%PDF") and pdf.stat().st_size > 10_000
    # LibreOffice's own values of the display formulas against the cached ones
    values = recalculated_values(path, tmp_path / "recalc")
    cached = openpyxl.load_workbook(path, data_only=True)[HISTOGRAM_SHEET]
    formulas = openpyxl.load_workbook(path)[HISTOGRAM_SHEET]
    checked = 0
    for row in formulas.iter_rows(min_row=HEADER + 2):
        for cell in row:
            if isinstance(cell.value, str) and cell.value.startswith("="):
                key = (HISTOGRAM_SHEET, cell.coordinate)
                assert values[key] == pytest.approx(cached[cell.coordinate].value, rel=1e-12)
                checked += 1
    assert checked == 2 * 50 * len(SUPPLIERS)


# ---------------------------------------------------------------------------------------------
# text from inputs is data
# ---------------------------------------------------------------------------------------------

def test_formula_text_is_neutralised_in_xlsx_and_csv(tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    evil = '=HYPERLINK("http://evil.example/","click")'
    path = write_book(inputs / "=cmd.xlsx", LINEAR_SETTINGS + [("samples", 1000), ("seed", 1)],
                      [["ID", "Lower", "Upper", "Sensitivity", "Supplier"],
                       ["+a", -0.1, 0.1, 1, "x"], ["@b", -0.1, 0.1, 1, "x"]])
    workbook = openpyxl.load_workbook(path)
    for row in (2, 3):  # text that looks like a formula, as a supplier's sheet may hold it
        cell = workbook["Contributors"].cell(row=row, column=5)
        cell.value, cell.data_type = evil, "s"
    workbook.save(path)
    out = tmp_path / "out"
    result = run_batch([inputs], output=out)
    assert result.entries[0].ok
    write_summary_files(result, out)
    ws = openpyxl.load_workbook(out / "summary.xlsx")[CONSOLIDATED_SHEET]
    header = [c.value for c in ws[HEADER + 1]]
    row = dict(zip(header, ws[HEADER + 2]))
    for key, text in (("File", "=cmd.xlsx"), ("Supplier", evil), ("Top contributor 1", None)):
        cell = row[key]
        assert cell.data_type == "s" and cell.quotePrefix, key
        if text is not None:
            assert cell.value == text
    assert row["Top contributor 1"].value.startswith(("+a", "@b"))
    with open(out / "summary.csv", encoding="utf-8-sig", newline="") as stream:
        raw = stream.read()
    line = raw.splitlines()[1]
    assert line.startswith('"\'=cmd.xlsx","\'=HYPERLINK(""http://evil.example/"",""click"")"')
    assert "\"'+a" in line or "\"'@b" in line
    fields = next(csv.reader([line]))
    assert all(not f.startswith(("=", "+", "-", "@", "\t", "\r")) for f in fields
               if f and not f.lstrip("-").replace(".", "").replace("e", "").isdigit())


# ---------------------------------------------------------------------------------------------
# inputs: what is skipped, seeds, executors
# ---------------------------------------------------------------------------------------------

def test_outputs_are_never_inputs_and_a_second_run_gives_the_same_table(tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    for sample in SUPPLIERS[:2]:
        shutil.copy(sample, inputs)
    out = inputs / "out"
    first = run_batch([inputs], RunOptions(samples=2000), output=out)
    write_summary_files(first, out)
    # a results copy under another name, and the summary CSV, beside the inputs
    shutil.copy(out / f"{SUPPLIERS[0].stem}.results.xlsx", inputs / "renamed.xlsx")
    shutil.copy(out / "summary.csv", inputs / "old-summary.csv")
    shutil.copy(out / f"{SUPPLIERS[0].stem}.results.xlsx", inputs / "x.results.xlsx")
    second = run_batch([inputs, *out.glob("*.xlsx"), inputs / SUPPLIERS[0].name],
                       RunOptions(samples=2000), output=out)
    write_summary_files(second, out)
    assert [e.name for e in second.entries] == [e.name for e in first.entries]
    assert [e.data for e in second.entries] == [e.data for e in first.entries]
    reasons = {s.path.name: s.reason for s in second.skipped}
    assert reasons == {
        "old-summary.csv": "a tolalloc batch summary",
        "renamed.xlsx": "written by tolalloc (it carries tolalloc's output marker)",
        "x.results.xlsx": "a tolalloc results workbook",
        # the output folder's files by what tolalloc wrote into them, not by where they lie
        f"{SUPPLIERS[0].stem}.results.xlsx": "a tolalloc results workbook",
        f"{SUPPLIERS[1].stem}.results.xlsx": "a tolalloc results workbook",
        "summary.xlsx": "written by tolalloc (it carries tolalloc's output marker)",
        SUPPLIERS[0].name: f"given twice (as {inputs / SUPPLIERS[0].name})"}


def test_seeds_derive_from_the_batch_seed_and_the_content(tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    a = shutil.copy(SUPPLIERS[0], inputs / "a.xlsx")
    b = shutil.copy(SUPPLIERS[0], inputs / "b.xlsx")   # the same bytes under another name
    c = shutil.copy(SUPPLIERS[1], inputs / "c.xlsx")
    forward = run_batch([a, b, c], RunOptions(samples=1000, seed=7))
    backward = run_batch([c, b, a], RunOptions(samples=1000, seed=7))
    seeds = {e.name: e.seed for e in forward.entries}
    assert seeds == {e.name: e.seed for e in backward.entries}
    assert seeds["a.xlsx"] == seeds["b.xlsx"] == derive_seed(7, _digest(a)) != seeds["c.xlsx"]
    assert forward.entries[0].monte_carlo == forward.entries[1].monte_carlo
    other = run_batch([a], RunOptions(samples=1000, seed=8))
    assert other.entries[0].seed != seeds["a.xlsx"]


def _with_measurements(path: Path, target: Path) -> Path:
    """A copy of a whole workbook with a Measurements sheet of 30 pins (deviations [um])."""
    workbook = openpyxl.load_workbook(path)
    ws = workbook.create_sheet("Measurements")
    ws.append(["Part", "pin_radius_error [um]"])
    ws.append(["Nominal", 0])
    for k, value in enumerate(pd.Series(range(30)).map(lambda i: -1.0 + 0.02 * ((7 * i) % 30))):
        ws.append([f"P{k}", float(value)])
    workbook.save(target)
    return target


def test_jobs_1_jobs_2_and_a_local_dask_cluster_give_the_same_results(tmp_path):
    pytest.importorskip("distributed")
    measured = _with_measurements(SUPPLIERS[0], tmp_path / "measured.xlsx")
    files = [str(p) for p in SUPPLIERS] + [str(measured)]
    results, chunked = {}, {}
    stack = build_stack(read_workbook(SUPPLIERS[0]))
    for label, jobs, scheduler in (("one", 1, None), ("pool", 2, None), ("dask", 2, "local")):
        with open_executor(jobs, scheduler) as parallel:
            results[label] = run_batch(
                files, RunOptions(samples=3000, seed=5), output=tmp_path / label,
                executor=parallel if parallel.executor is not None else None, replicates=10)
            # the helper for `tolalloc run --scheduler`: one Monte Carlo's chunks through it
            chunked[label] = simulate(stack, 0.0, 1.0, samples=3 * CHUNK + 5, rng=11,
                                      executor=parallel.executor,
                                      workers=parallel.workers).to_dict()
    assert chunked["pool"] == chunked["one"] == chunked["dask"]
    one = results["one"]
    assert all(e.ok for e in one.entries)
    assert one.entries[-1].data["as_measured"]["yield"] is not None
    for label in ("pool", "dask"):
        assert [e.data for e in results[label].entries] == [e.data for e in one.entries], label
        for entry in one.entries:
            mine = json.loads((tmp_path / label / f"{entry.stem}.json").read_text())
            theirs = json.loads((tmp_path / "one" / f"{entry.stem}.json").read_text())
            assert mine == theirs, (label, entry.name)


def test_any_exception_of_an_input_is_its_failure(tmp_path, monkeypatch):
    real = tolalloc.pipeline.run

    def flaky(project, options=None):
        if project.path.name == SUPPLIERS[1].name:
            raise RuntimeError("disk on fire")
        return real(project, options)

    monkeypatch.setattr(tolalloc.pipeline, "run", flaky)
    result = run_batch(SUPPLIERS, RunOptions(samples=1000))
    assert [e.status for e in result.entries] == ["ok", "error", "ok"]
    (problem,) = result.entries[1].problems
    assert problem.startswith(f"unexpected error while running {SUPPLIERS[1].name} "
                              "(RuntimeError: disk on fire)")
    assert result.exit_code == 2


class _BrokenPool(Executor):
    """Runs tasks in this process, except one whose worker 'dies'."""

    def __init__(self, victim: str):
        self.victim = victim
        self._max_workers = 2

    def submit(self, fn, *args, **kwargs):
        if args[0].name == "refused" + self.victim:
            raise TypeError("cannot pickle the task")
        future = Future()
        if args[0].name == self.victim:
            future.set_exception(BrokenProcessPool("a child process terminated abruptly"))
        else:
            future.set_result(fn(*args, **kwargs))
        return future


def test_a_worker_that_dies_fails_its_input_only(tmp_path):
    result = run_batch(SUPPLIERS, RunOptions(samples=1000),
                       executor=_BrokenPool(SUPPLIERS[0].name))
    assert [e.status for e in result.entries] == ["error", "ok", "ok"]
    assert "the worker process running" in result.entries[0].problems[0]
    refused = shutil.copy(SUPPLIERS[1], tmp_path / f"refused{SUPPLIERS[0].name}")
    result = run_batch([refused, SUPPLIERS[2]], RunOptions(samples=1000),
                       executor=_BrokenPool(SUPPLIERS[0].name))
    assert [e.status for e in result.entries] == ["error", "ok"]
    assert "TypeError: cannot pickle the task" in result.entries[0].problems[0]


def test_measurement_files_named_on_the_command_line(tmp_path):
    """--measured SUPPLIER=FILE attaches a file of any name (a long Measurements CSV)."""
    values = [-0.0010 + 0.00002 * ((11 * k) % 31) for k in range(31)]
    cmm = tmp_path / "cmm-export.csv"
    cmm.write_text("ID,Part,Value,Unit\n" + "".join(f"24,P{k},{v!r},mm\n"
                                                     for k, v in enumerate(values)),
                   encoding="utf-8")
    sheet = BASE_SET / "pins-acme.xlsx"
    result = run_batch([sheet], RunOptions(samples=2000), base=DESIGN, replicates=5,
                       measured=[f"pins-acme.xlsx={cmm}"])
    (entry,) = result.entries
    assert entry.ok, entry.problems
    files = [f["path"] for f in entry.data["files"] if f["role"] == "measurements"]
    assert files == [str(BASE_SET / "pins-acme.measured.csv"), str(cmm)]
    # two files of one supplier measure pin_radius_error: their parts are pooled
    rows = {r["id"]: r for r in entry.data["measured"]}
    assert rows["pin_radius_error"]["n"] == 25 + 31
    with pytest.raises(InputError, match="is not one of the batch's supplier sheets"):
        run_batch([sheet], base=DESIGN, measured=[f"nobody.xlsx={cmm}"])


def test_the_progress_bar():
    import io

    from tolalloc.batch import BatchEntry
    from tolalloc.batch_cli import BatchProgress

    stream = io.StringIO()
    progress = BatchProgress(stream, width=10)
    progress(1, 4, BatchEntry(Path("a.xlsx"), "ok"))
    progress(4, 4, BatchEntry(Path("b.xlsx"), "input error"))
    text = stream.getvalue()
    assert "[##........] 1/4 inputs" in text
    assert "[##########] 4/4 inputs, 1 failed" in text and text.endswith("\n")


def test_check_output_folder_refuses_files_of_others(tmp_path):
    folder = tmp_path / "out"
    assert check_output_folder(folder, ["a"]) == folder and folder.is_dir()
    (folder / "a.json").write_text("{}", encoding="utf-8")
    with pytest.raises(OutputError, match="holds files tolalloc did not write"):
        check_output_folder(folder, ["a"])
    check_output_folder(folder, ["a"], overwrite=True)
    (tmp_path / "file").write_text("x", encoding="utf-8")
    with pytest.raises(OutputError, match="is a file"):
        check_output_folder(tmp_path / "file")
    with pytest.raises(OutputError, match="does not exist"):
        check_output_folder(tmp_path / "no" / "out")


# ---------------------------------------------------------------------------------------------
# the command line
# ---------------------------------------------------------------------------------------------

def test_cli_batch_folder_json_and_exit_codes(tmp_path, capsys):
    out = tmp_path / "out"
    code = cli.main(["batch", "--base", str(DESIGN), str(BASE_SET / "wheels-kurz.csv"),
                     str(BASE_SET / "pins-acme.xlsx"), "-o", str(out), "--jobs", "1",
                     "--samples", "2000", "--bootstrap", "0", "--json",
                     "--combine", f"{BASE_SET / 'pins-acme.xlsx'}+{BASE_SET / 'wheels-kurz.csv'}"])
    document = json.loads(capsys.readouterr().out)
    assert code == 0 == document["summary"]["exit_code"]
    assert [f["name"] for f in document["files"]] == [
        "wheels-kurz.csv", "pins-acme.xlsx", "pins-acme.xlsx+wheels-kurz.csv"]
    assert document["output"] == str(out)
    assert document["summary_files"] == [str(out / n) for n in ("summary.xlsx", "summary.csv",
                                                                "summary.json")]
    assert document["batch"]["base"]["path"] == str(DESIGN)
    # a human summary, worst yield first, and what was written
    code = cli.main(["batch", "--base", str(DESIGN), str(BASE_SET / "wheels-kurz.csv"), "-o",
                     str(out), "--jobs", "1", "--samples", "2000"])
    text = capsys.readouterr().out
    assert code == 0 and "wheels-kurz.csv: ok (Kurz Zykloid)" in text
    assert f"wrote {out / 'summary.xlsx'}" in text and "ran on this process" in text
    # bad arguments: exit 2 with a message
    assert cli.main(["batch", str(SUPPLIERS[0]), "-o", str(out), "--combine", "a+b"]) == 2
    assert "give the base with --base" in capsys.readouterr().err
    assert cli.main(["batch", str(tmp_path / "*.nothing"), "-o", str(out)]) == 2
    assert "no file matches the pattern" in capsys.readouterr().err
    assert cli.main(["batch", "-o", str(out)]) == 2
    assert cli.main(["batch", str(SUPPLIERS[0]), "-o", str(out), "--measured", "nonsense"]) == 2
    assert "write SUPPLIER=FILE" in capsys.readouterr().err


def test_cli_summary_file_as_before(tmp_path, capsys):
    """-o SUMMARY.xlsx writes the summary workbook alone, as the batch did before."""
    summary = tmp_path / "summary.xlsx"
    code = cli.main(["batch", *map(str, SUPPLIERS), "-o", str(summary), "--jobs", "1",
                     "--samples", "2000"])
    assert code == 0 and is_tolalloc_output(summary)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.xlsx"]
    table = pd.read_excel(summary, sheet_name=CONSOLIDATED_SHEET, header=HEADER, engine="openpyxl")
    assert sorted(table["File"]) == sorted(p.name for p in SUPPLIERS)
    (tmp_path / "mine.xlsx").write_bytes(SUPPLIERS[0].read_bytes())
    assert cli.main(["batch", *map(str, SUPPLIERS), "-o", str(tmp_path / "mine.xlsx")]) == 2
    assert "is not an output tolalloc wrote" in capsys.readouterr().err


def test_human_summary_lists_problems_cpk_rows_and_skipped(whole, builds):
    text = batch_summary(whole["result"])
    assert "supplier-D.xlsx: input error" in text
    assert f"{len(whole['result'].entries) - 5} of {len(whole['result'].entries)} inputs ok" in text
    text = batch_summary(builds["result"])
    assert "Cpk below target: pin_radius_error made by Acme Pins" in text
    assert "skipped " in text and "the base design (--base)" in text


def test_write_batch_summary_refuses_an_input(whole):
    with pytest.raises(OutputError, match="is one of the input workbooks"):
        write_batch_summary(whole["result"], whole["inputs"] / SUPPLIERS[0].name)


def test_no_input_is_a_clear_error(tmp_path):
    with pytest.raises(InputError, match="No workbooks were given"):
        run_batch([])
    (tmp_path / "x.json").write_bytes(b"{}")  # a *.results.xlsx is judged by its content
    with pytest.raises(InputError, match="every file given was skipped"):
        run_batch([tmp_path / "x.json"])


# ---------------------------------------------------------------------------------------------
# the samples
# ---------------------------------------------------------------------------------------------

def _values(path: Path):
    if path.suffix == ".csv":
        return path.read_text(encoding="utf-8")
    workbook = openpyxl.load_workbook(path)
    return {title: [[c.value for c in r] for r in workbook[title].iter_rows()]
            for title in workbook.sheetnames}


def test_supplier_samples_match_their_builder(tmp_path):
    sys.path.insert(0, str(ROOT / "samples"))
    try:
        import build_supplier_samples
    finally:
        sys.path.remove(str(ROOT / "samples"))
    built = build_supplier_samples.build(tmp_path) + build_supplier_samples.build_base(
        tmp_path / "base")
    shipped = SUPPLIERS + [BASE_SET / p.name for p in built[len(SUPPLIERS):]]
    assert sorted(p.name for p in BASE_SET.iterdir()) == sorted(p.name for p in built[3:])
    for fresh, sample in zip(built, shipped):
        assert _values(fresh) == _values(sample), (
            f"{sample} is out of date: run `python samples/build_supplier_samples.py`")


def test_supplier_bands_differ_as_described():
    """B: tighter pin/hole bands about Table 1's centres; C: wider cycloid pitch."""
    def bands(path):
        return {c.id: (c.lower, c.upper) for c in read_workbook(path).contributors}
    a, b, c = (bands(p) for p in SUPPLIERS)
    for key in ("pin_hole_radius_error", "pin_hole_position_error", "pin_circle_radius_error",
                "pin_radius_error"):
        assert b[key][1] - b[key][0] == pytest.approx(0.6 * (a[key][1] - a[key][0]))
        assert sum(b[key]) == pytest.approx(sum(a[key]))
    # paper Table 1: cycloid cumulative pitch -7 .. +1 um; supplier C -10 .. +2 um
    assert a["cycloid_pitch_error"] == pytest.approx((-0.007, 0.001))
    assert c["cycloid_pitch_error"] == pytest.approx((-0.010, 0.002))
    assert {k: v for k, v in c.items() if k != "cycloid_pitch_error"} == {
        k: v for k, v in a.items() if k != "cycloid_pitch_error"}
