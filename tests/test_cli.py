"""The CLI through main([...]): exit codes, JSON shape, nothing written on bad input."""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import LINEAR_SETTINGS
from openpyxl.utils import get_column_letter

from tolalloc.cli import main
from tolalloc.schema import COLUMNS

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "samples" / "RV-40E-121.xlsx"


def run_json(capsys, *args, write: bool = False) -> dict:
    """``tolalloc run ... --json`` (with --no-output unless ``write``), parsed."""
    extra = [] if write else ["--no-output"]
    assert main(["run", *map(str, args), "--json", *extra]) == 0
    out = capsys.readouterr().out
    return json.loads(out)  # exactly one JSON object: json.loads rejects trailing text


@pytest.fixture
def sample(tmp_path) -> Path:
    copy = tmp_path / SAMPLE.name
    shutil.copy(SAMPLE, copy)
    return copy


def test_run_json_has_the_documented_keys(capsys, sample):
    doc = run_json(capsys, sample)
    for key in ("model", "unit", "limits", "nominal", "mean", "worst_case", "rss", "contributors"):
        assert key in doc
    assert doc["model"] == "rv-reducer" and doc["unit"] == "arcmin"
    assert doc["limits"] == {"lower": 0.0, "upper": 1.0}
    assert set(doc["nominal"]) == {"stage1", "stage2", "stage3", "total"}
    assert set(doc["mean"]) == {"stage1", "stage2", "stage3", "total"}
    assert {"min", "max"} <= set(doc["worst_case"])
    assert {"mean", "sigma", "min", "max"} <= set(doc["rss"])
    # nominal: every deviation zero leaves only the modification backlash (0.1095', model.md 3.1)
    assert doc["nominal"]["total"] == pytest.approx(0.1095, abs=5e-5)
    assert doc["nominal"]["stage1"] == 0.0 and doc["nominal"]["stage3"] == 0.0
    rows = {row["id"]: row for row in doc["contributors"]}
    # sensitivities in arcmin per mm, bands in mm (the sample gives them in um)
    crank = rows["crank_bearing_clearance"]
    assert crank["sensitivity"] == pytest.approx(10800 / math.pi / 36)  # paper 1.3, a0 = 36
    assert (crank["lower"], crank["upper"], crank["stage"]) == (0.0, 0.002, 3)
    assert rows["pin_hole_radius_error"]["sensitivity"] == pytest.approx(
        2 * 10800 / math.pi / (1.3 * 39))  # A = 2 (docs/model.md 3.3, the table)
    assert doc["rss"]["min"] == pytest.approx(doc["rss"]["mean"] - 3 * doc["rss"]["sigma"])


def test_run_json_for_a_linear_stack(capsys, book):
    path = book(settings=LINEAR_SETTINGS, contributors=[
        ["ID", "Lower", "Upper", "Sensitivity", "Nominal"],
        ["housing", -0.1, 0.1, 1, 50.0], ["shaft", -0.05, 0.05, -1, 49.5]])
    doc = run_json(capsys, path)
    assert doc["nominal"] == {"total": 0.5}  # 50 - 49.5
    assert doc["worst_case"]["min"] == pytest.approx(0.35)  # 0.5 - 0.1 - 0.05
    assert doc["worst_case"]["max"] == pytest.approx(0.65)
    assert [row["stage"] for row in doc["contributors"]] == [None, None]


def test_human_summary(capsys, sample):
    assert main(["run", str(sample), "--no-output"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("RV-40E-121.xlsx: rv-reducer, 16 contributors, window [0, 1] arcmin")
    assert "worst case" in out and "RSS (3σ)" in out


def test_bad_workbook_exits_2_lists_problems_and_writes_nothing(capsys, book, tmp_path):
    path = book(settings=LINEAR_SETTINGS, contributors=[
        ["ID", "Lower", "Upper", "Sensitivity"], ["a", "x", 1, 1], ["a", 2, 1, 1]])
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["run", str(path), "--json"]) == 2
    captured = capsys.readouterr()
    error = json.loads(captured.out)["error"]  # --json: still exactly one object on stdout
    assert (error["type"], error["exit_code"], len(error["problems"])) == ("WorkbookError", 2, 3)
    assert captured.err.splitlines() == [
        "tolalloc: 3 problems:",
        "  Contributors!B2: 'x' is not a number; expected lower end of the deviation band in mm",
        "  Contributors!A3: duplicate ID 'a' (first at Contributors!A2); IDs must be unique",
        "  Contributors!B3:C3: Lower 2 is above Upper 1; the band is [Lower, Upper]: swap the two "
        "values"]
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_check(capsys, sample):
    assert main(["check", str(sample)]) == 0
    lines = capsys.readouterr().out.splitlines()
    # the Monte Carlo's time is measured (tolalloc.budget; tests/test_time_limits.py): three
    # runs, the allocated bands, the bands as submitted and the stagger design; and the
    # what-if's Monte Carlo points (tolalloc.whatif: 11 scales + 5 halved rows + at most 10
    # allocated rows = 26 points of 10,000 samples)
    estimate = lines.pop(3)
    assert estimate.startswith("  Monte Carlo: 3 runs of 100,000 samples and the what-if's "
                               "260,000 samples: about ")
    assert estimate.endswith("; the limit is max_seconds = 300 s")
    assert lines == [
        f"{sample}: OK (rv-reducer, 16 contributors, unit arcmin)",
        # Table 2 of the paper: K1 = 0.8125, Zp = 40, i = 121, r1 = 9, a0 = 36 (docs/model.md 1)
        "  geometry: K1 0.8125, Zp 40, ratio 121, r1 9 mm, a0 36 mm; stage 1: 6, stage 2: 9, "
        "stage 3: 1",
        "  window [0, 1] arcmin; method least-cost; yield by monte-carlo",
        # the mapping it used: the template's own headers, one per column
        "  note: Contributors: columns read: "
        + "; ".join(f"{c.header} <- '{c.header}' ({get_column_letter(j)}1)"
                    for j, c in enumerate(COLUMNS, start=1))]


def test_missing_file(capsys, tmp_path):
    assert main(["check", str(tmp_path / "nope.xlsx")]) == 2
    assert capsys.readouterr().err == (
        f"tolalloc: error:\n  {tmp_path / 'nope.xlsx'}: no such file; check the path.\n")


def test_new_writes_a_template_and_refuses_to_overwrite(capsys, tmp_path):
    target = tmp_path / "mine.xlsx"
    assert main(["new", "linear", str(target)]) == 0
    first = target.read_bytes()
    assert main(["new", "rv-reducer", str(target)]) == 2
    assert "already exists; pass --force to replace it" in capsys.readouterr().err
    assert target.read_bytes() == first
    assert main(["new", "rv-reducer", str(target), "--force"]) == 0


def test_python_dash_m(sample):
    done = subprocess.run([sys.executable, "-m", "tolalloc", "run", str(sample), "--json",
                           "--no-output"],
                          capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["model"] == "rv-reducer"


def with_settings(source: Path, target: Path, **values) -> Path:
    """A copy of a workbook with some Settings values replaced (keys must exist)."""
    import openpyxl

    wb = openpyxl.load_workbook(source)
    rows = {r[0].value: r for r in wb["Settings"].iter_rows(min_row=2)}
    for key, value in values.items():
        rows[key][1].value = value
    wb.save(target)
    return target


def test_run_allocates_and_reports_it(capsys, tmp_path):
    doc = run_json(capsys, SAMPLE)
    allocation = doc["allocation"]
    assert (allocation["method"], allocation["criterion"], allocation["status"]) == (
        "least-cost", "statistical", "optimal")
    rows = {row["id"]: row for row in allocation["rows"]}
    assert set(rows) == {c["id"] for c in doc["contributors"]}
    for row in rows.values():
        assert {"id", "lower", "upper", "width", "locked", "at_limit"} <= set(row)
        assert row["width"] == pytest.approx(row["upper"] - row["lower"])
    # stage-1 root-term rows keep their bands (docs/model.md 2: inside Jn they are not linear)
    assert rows["helix_deviation"]["kept"] and rows["helix_deviation"]["at_limit"] == "root-term"
    assert not rows["helix_deviation"]["locked"]  # kept by the model, not locked by the user
    # the allocated stack meets the statistical criterion: mean -+ z sigma inside [0, 1] with
    # z = Phi^-1((1 + 0.9973) / 2) = 2.99998 for the sample's 99.73 % two-sided target
    from statistics import NormalDist

    z = NormalDist().inv_cdf((1 + 0.9973) / 2)
    achieved = allocation["achieved"]
    assert achieved["mean"] + z * achieved["sigma"] <= 1.0 + 1e-9
    assert achieved["mean"] - z * achieved["sigma"] >= -1e-9


def test_infeasible_allocation_exits_3_with_an_explanation(capsys, tmp_path):
    path = with_settings(SAMPLE, tmp_path / "tight.xlsx", method="centering",
                         criterion="worst-case")
    assert main(["run", str(path), "--json", "--no-output"]) == 3
    allocation = json.loads(capsys.readouterr().out)["allocation"]
    assert allocation["status"] == "infeasible"
    assert allocation["message"].startswith("Infeasible: with the band widths fixed")
    assert "does not fit the window [0, 1] arcmin" in allocation["message"]


def test_linear_sample_reproduces_the_handbook(capsys):
    """samples/motor-assembly-gap.xlsx is Drake's ch. 9 motor assembly in mm: the published
    worst case 0.0615 +- 0.0955 in, RSS +- 0.0381 in, MRSS +- 0.0505 in (x 25.4)."""
    doc = run_json(capsys, ROOT / "samples" / "motor-assembly-gap.xlsx")
    inch = 25.4
    assert doc["unit"] == "mm" and "stage1" not in doc["nominal"]
    assert doc["mean"]["total"] == pytest.approx(0.0615 * inch, abs=1e-9)
    assert doc["worst_case"]["min"] == pytest.approx((0.0615 - 0.0955) * inch, abs=1e-9)
    assert doc["worst_case"]["max"] == pytest.approx((0.0615 + 0.0955) * inch, abs=1e-9)
    assert 3 * doc["rss"]["sigma"] == pytest.approx(0.0381 * inch, abs=5e-5 * inch)
    assert doc["modified_rss"]["max"] - doc["mean"]["total"] == pytest.approx(
        0.0505 * inch, abs=5e-5 * inch)


def test_monte_carlo_seed_and_samples_from_the_command_line(capsys):
    first = run_json(capsys, SAMPLE, "--seed", 7, "--samples", 20000)
    again = run_json(capsys, SAMPLE, "--seed", 7, "--samples", 20000)
    other = run_json(capsys, SAMPLE, "--seed", 8, "--samples", 20000)
    mc = first["monte_carlo"]
    assert {"samples", "seed", "yield", "yield_ci95", "below_lower", "above_upper", "mean", "std",
            "percentiles", "stages", "variance_share"} <= set(mc)
    assert (mc["samples"], mc["seed"], first["seed"]) == (20000, 7, 7)
    assert mc == again["monte_carlo"]  # the same seed gives the same numbers
    assert mc["yield"] != other["monte_carlo"]["yield"] or mc["mean"] != other["monte_carlo"]["mean"]
    assert mc["bands"] == "allocated"  # the sample allocates; Monte Carlo checks the new bands
    low, high = mc["yield_ci95"]
    assert low <= mc["yield"] <= high
    assert mc["yield"] == pytest.approx(1 - mc["below_lower"] - mc["above_upper"])
    assert set(mc["stages"]) == {"stage1", "stage2", "stage3"}
    assert sum(mc["variance_share"].values()) == pytest.approx(1.0, abs=0.02)


def test_sheet_seed_is_used_and_a_missing_seed_is_recorded(capsys, tmp_path):
    assert run_json(capsys, SAMPLE, "--samples", 1000)["seed"] == 121  # the sample's Settings
    path = with_settings(SAMPLE, tmp_path / "noseed.xlsx", seed=None)
    doc = run_json(capsys, path, "--samples", 1000)
    assert isinstance(doc["seed"], int) and doc["monte_carlo"]["seed"] == doc["seed"]
    repeat = run_json(capsys, path, "--samples", 1000, "--seed", doc["seed"])
    assert repeat["monte_carlo"]["yield"] == doc["monte_carlo"]["yield"]


def test_exact_and_monte_carlo_agree_on_the_linear_sample(capsys, tmp_path):
    path = with_settings(ROOT / "samples" / "motor-assembly-gap.xlsx", tmp_path / "both.xlsx",
                         yield_method="both")
    doc = run_json(capsys, path, "--samples", 200000)
    exact, mc = doc["exact"], doc["monte_carlo"]
    low, high = mc["yield_ci95"]
    assert low <= exact["yield"] <= high
    # normal rows: the exact mean and std are the RSS ones (sum of normal variables)
    assert exact["std"] == pytest.approx(doc["rss"]["sigma"], rel=1e-9)
    assert mc["std"] == pytest.approx(exact["std"], rel=0.01)  # 200k samples: ~0.16 % s.e.
    assert exact["linearised"] is False


def test_stagger_angle_in_the_json(capsys, tmp_path):
    path = with_settings(SAMPLE, tmp_path / "stagger.xlsx", stagger_angle=0.1)
    doc = run_json(capsys, path, "--samples", 20000)
    stagger = doc["stagger"]
    assert stagger["angle"] == 0.1 and {"yield", "preload"} <= set(stagger)
    assert stagger["preload"]["max"] >= 0.0


def test_run_writes_the_results_workbook_beside_the_input(capsys, sample):
    before = sample.read_bytes()
    doc = run_json(capsys, sample, "--samples", 2000, write=True)
    output = sample.with_name("RV-40E-121.results.xlsx")
    assert doc["output"] == str(output) and output.exists()
    assert sample.read_bytes() == before  # the input is never modified
    # a second run replaces tolalloc's own output without --force
    assert main(["run", str(sample), "--samples", "2000"]) == 0
    assert capsys.readouterr().out.rstrip().endswith(f"wrote {output}")


def test_run_refuses_to_overwrite_a_foreign_file(capsys, sample, tmp_path):
    foreign = tmp_path / "report.xlsx"
    shutil.copy(SAMPLE, foreign)
    before = foreign.read_bytes()
    assert main(["run", str(sample), "-o", str(foreign), "--samples", "1000"]) == 2
    assert "already exists and is not an output tolalloc wrote" in capsys.readouterr().err
    assert foreign.read_bytes() == before
    assert main(["run", str(sample), "-o", str(foreign), "--samples", "1000", "--force"]) == 0


def test_in_place_keeps_a_backup(capsys, sample):
    before = sample.read_bytes()
    assert main(["run", str(sample), "--in-place", "--samples", "1000"]) == 0
    backup = sample.with_name(sample.name + ".bak")
    assert backup.read_bytes() == before
    assert sample.read_bytes() != before


def test_conflicting_output_options(capsys, sample):
    assert main(["run", str(sample), "--no-output", "-o", "x.xlsx"]) == 2
    assert capsys.readouterr().err == (
        "tolalloc: error: --no-output cannot be combined with -o or --in-place\n")


def test_percent_never_rounds_onto_0_or_100():
    from tolalloc.formatting import percent, percent_format

    assert percent(1.0) == "100%" and percent(0.0) == "0%"
    assert percent(0.9999994) == "99.9999%"
    assert percent(0.99999996) == "99.999996%"  # 0.04 ppm out is not 100 %
    assert percent(3e-9) == "0.0000003%"
    assert percent(0.5) == "50.0000%" and percent(0.5, " ") == "50.0000 %"
    # the workbook's number format shows the same digits (one rule, tolalloc.formatting)
    assert percent_format(0.99999996) == "0.000000%" and percent_format(0.5) == "0.0000%"
    assert percent_format(1.0) == "0%" and percent_format(None) == "0.0000%"


def test_negative_seed(capsys, sample):
    assert main(["run", str(sample), "--seed", "-1"]) == 2
    assert capsys.readouterr().err == "tolalloc: error: --seed must be 0 or more\n"


def test_progress_bar_waits_a_second_then_draws_on_one_line(monkeypatch):
    import io

    from tolalloc import cli

    clock = iter([100.0, 100.5, 101.5, 102.0])  # start, then each call's time
    monkeypatch.setattr(cli.time, "monotonic", lambda: next(clock))
    stream = io.StringIO()
    bar = cli.ProgressBar(stream=stream, delay=1.0, width=10)
    bar(10, 100)   # 0.5 s in: nothing yet
    assert stream.getvalue() == ""
    bar(50, 100)   # 1.5 s in: drawn
    bar(100, 100)  # done: ends the line
    lines = stream.getvalue().split("\r")[1:]
    assert lines[0] == "  Monte Carlo [#####.....] 50/100 samples, 33/s"
    assert lines[1] == "  Monte Carlo [##########] 100/100 samples, 50/s\n"


def test_no_progress_bar_in_json_mode_or_into_a_pipe(capsys, sample):
    assert main(["run", str(sample), "--samples", "5000", "--no-output"]) == 0
    assert "Monte Carlo [" not in capsys.readouterr().err  # stdout is not a terminal here


def test_batch_consolidates_supplier_sheets(capsys, tmp_path, book):
    suppliers = sorted((ROOT / "samples" / "suppliers").glob("*.xlsx"))
    bad = book("bad.xlsx", settings=LINEAR_SETTINGS,
               contributors=[["ID", "Lower", "Upper", "Sensitivity"], ["a", 2, 1, 1]])
    summary = tmp_path / "summary.xlsx"
    status = main(["batch", *map(str, suppliers), str(bad), "-o", str(summary), "--json",
                   "--samples", "2000"])
    assert status == 2  # one workbook had bad input; the others still ran
    doc = json.loads(capsys.readouterr().out)
    assert doc["output"] == str(summary) and summary.exists()
    statuses = [f["status"] for f in doc["files"]]
    assert statuses == ["ok", "ok", "ok", "input error"]
    assert doc["files"][3]["problems"] == [
        "Contributors!B2:C2: Lower 2 is above Upper 1; the band is [Lower, Upper]: swap the two "
        "values"]
    assert all(f["samples"] == 2000 for f in doc["files"][:3])


def test_an_output_open_in_excel_is_refused_even_with_force(capsys, sample, tmp_path):
    target = tmp_path / "report.xlsx"
    target.write_bytes(b"not really a workbook")
    (tmp_path / "~$report.xlsx").write_bytes(b"")  # Excel's lock file beside it
    assert main(["run", str(sample), "-o", str(target), "--force", "--samples", "1000"]) == 2
    assert "is open in a spreadsheet application" in capsys.readouterr().err
    assert target.read_bytes() == b"not really a workbook"


def test_in_place_refuses_to_drop_the_users_shapes(capsys, sample):
    import zipfile

    from conftest import SHAPE_ANCHOR

    import openpyxl
    from openpyxl.chart import BarChart, Reference

    # a chart gives the sheet a drawing part; the shape is added into it
    wb = openpyxl.load_workbook(sample)
    ws = wb["Contributors"]
    chart = BarChart()
    chart.add_data(Reference(ws, min_col=5, min_row=1, max_row=5), titles_from_data=True)
    ws.add_chart(chart, "Z2")
    plain = sample.with_name("plain.xlsx")
    wb.save(plain)
    with zipfile.ZipFile(plain) as source, zipfile.ZipFile(sample, "w") as target:
        for item in source.infolist():
            data = source.read(item)
            if item.filename.startswith("xl/drawings/drawing") and item.filename.endswith(".xml"):
                data = data.replace(b"</wsDr>", SHAPE_ANCHOR.encode() + b"</wsDr>")
            target.writestr(item, data)
    before = sample.read_bytes()
    assert main(["run", str(sample), "--in-place", "--samples", "1000"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tolalloc: error:\n  --in-place would drop or alter parts of the workbook")
    assert "Rounded Rectangle 1" in err
    assert sample.read_bytes() == before
    assert not sample.with_name(sample.name + ".bak").exists()
    assert main(["run", str(sample), "--in-place", "--force", "--samples", "1000"]) == 0


def test_run_gives_the_same_numbers_in_processes_and_on_a_local_dask_cluster(capsys, tmp_path):
    """The Monte Carlo's chunks run wherever --jobs / --scheduler say; a seed gives the same
    numbers everywhere (tolalloc.montecarlo: a chunk's stream is decided by its index)."""
    pytest.importorskip("distributed", reason="the dask extra is not installed")
    gap = ROOT / "samples" / "motor-assembly-gap.xlsx"
    documents = []
    for extra in ([], ["--jobs", "2"], ["--scheduler", "local", "--jobs", "2"]):
        assert main(["run", str(gap), "--json", "--no-output", "--samples", "2e5", "--seed", "9",
                     *extra]) == 0
        documents.append(json.loads(capsys.readouterr().out)["monte_carlo"])
    assert documents[0] == documents[1] == documents[2]


def test_the_command_holds_blas_to_one_thread_from_numpys_first_load():
    # OpenBLAS reads OPENBLAS_NUM_THREADS once, when numpy loads it: the command's modules
    # must set it before they import numpy (on this machine's cores it would be their count)
    script = ("import os, threadpoolctl, tolalloc.cli; "
              "print(os.environ['OPENBLAS_NUM_THREADS'], [i['num_threads'] for i in "
              "threadpoolctl.threadpool_info() if i['user_api'] == 'blas'])")
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).resolve().parents[1]),
                                         env.get("PYTHONPATH", "")])
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         env=env, check=True).stdout.split(maxsplit=1)
    assert out[0] == "1" and all(n == 1 for n in json.loads(out[1])), out


def test_a_report_path_named_as_the_other_kind_is_refused(capsys, tmp_path):
    # an HTML report to R.pdf (or a PDF to R.html) would be a file in the wrong format under
    # its name: refused before the run, nothing written
    source = tmp_path / "rv.xlsx"
    shutil.copy(SAMPLE, source)
    assert main(["run", str(source), "--samples", "2000", "--report",
                 str(tmp_path / "R.pdf")]) == 2
    assert ("'" + str(tmp_path / "R.pdf") + "' is given as the path of the HTML report "
            "(tolalloc report -o, tolalloc run --report) but is named .pdf: write that file "
            "with --pdf (tolalloc report) or --report-pdf (tolalloc run), or give the HTML "
            "report a .html name.") in capsys.readouterr().err
    assert main(["run", str(source), "--samples", "2000", "--report-pdf",
                 str(tmp_path / "R.HTML")]) == 2
    assert "but is named .HTML: write that file with -o (tolalloc report) or --report " \
        "(tolalloc run)" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rv.xlsx"]


def test_the_set_examples_of_the_help_and_the_readme_are_accepted(capsys, sample):
    """Every `--set KEY=VALUE` with a concrete value that `--help` or the README gives is read
    on the RV sample by `check` (the help's example once set method=statistical, a criterion's
    value, and exited 2); placeholders such as KEY=VALUE or max_seconds=N are left out."""
    import re

    from tolalloc.cli import build_parser

    helps = [action.help for group in build_parser()._subparsers._group_actions
             for sub in group.choices.values() for action in sub._actions
             if action.dest == "set"]
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    found = {m.groups() for text in [*helps, readme]
             for m in re.finditer(r"--set ([a-z_0-9]+)=([a-z0-9.+-]+)\b(?![A-Za-z])", text)}
    examples = {(key, value) for key, value in found if not value.isupper()}
    assert helps and ("criterion", "statistical") in examples, examples
    arguments = [a for key, value in sorted(examples) for a in ("--set", f"{key}={value}")]
    assert main(["check", str(sample), *arguments]) == 0, capsys.readouterr().err
