"""The report of the results workbook of several outputs (``tolalloc report OUT.results.xlsx``;
tolalloc.htmlreport.readback on what tolalloc.writer.write_outputs_results wrote): the
document rebuilt from the workbook equals the run's JSON document key by key wherever the
workbook holds the key; the keys it does not hold are named here and are absent, never made
up; the report of the workbook shows the roll-up, the joint yield and verdict and the joint
allocation with the numbers of the report of the JSON, then each output's own sections."""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import openpyxl
import pytest
from scipy import stats

from tolalloc import api
from tolalloc import document as layout
from tolalloc.cli import main
from tolalloc.htmlreport import readback, render_html
from test_htmlreport import check_numbers, number_spans

SAMPLES = Path(__file__).resolve().parents[1] / "samples"
#: a linear stack that allocates jointly (least-cost) and a formula model that does not
SAMPLE_FILES = {"gearbox": "gearbox-end-play-and-seal-gap.xlsx",
                "pin": "pin-in-bore-two-gaps.xlsx", "rv": "RV-40E-121-stages.xlsx"}
#: the runs with every output's rare-event yield (the joint failure bounds)
RARE = {"pin"}

#: what the sheets of one output's run do not hold (the single-output read-back's limits,
#: tolalloc.htmlreport.readback): the run's provenance and reading notes, the what-if, the
#: formula model's own sections, the statistical stack's z values and method, the allocation's
#: solver, attempts and widths, the contributors' input columns, the Monte Carlo of the
#: workbook bands beyond its yield, interval, shares, mean and std
ONE_OUTPUT_NOT_HELD = (
    "input_sha256", "output", "reading_notes", "title_block", "what_if", "formula",
    "nonlinear", "verdict.statistical_range", "allocated_verdict.statistical_range",
    "allocated_verdict.yield_target", "statistical.z_lower", "statistical.z_upper",
    "statistical.basis", "statistical.linearised", "statistical.method",
    "statistical.nonlinearity", "monte_carlo.percentile_resolution",
    *(f"submitted_monte_carlo.{key}" for key in (
        "histogram", "interval", "max", "min", "percentile_resolution", "percentiles", "seed",
        "stages", "variance_share")),
    "allocation.achieved.lower_margin", "allocation.achieved.upper_margin",
    "allocation.attempts", "allocation.binding_side", "allocation.solver",
    "allocation.rows.*.width",
    *(f"contributors.*.{key}" for key in (
        "band_written", "cp", "cpk", "description", "distribution", "mean", "mean_shift",
        "model_id", "nominal", "sensitivity_from", "supplier")),
    # the RV model: stage 2's first contact (the JSON's own section) and the total among the
    # stages' worst cases (the Worst case min and max are it)
    "stage2_first_contact", "worst_case.stages.total")
#: what the Summary and Allocation sheets of several outputs do not hold (said in the notes):
#: the exact joint yield's share outside each window (and its sample count, 0: it draws
#: none), the joint verdict's worst case and statistical range (a joint verdict has neither),
#: the joint allocation's note on an output that cannot be met alone
SEVERAL_NOT_HELD = ("outputs.joint_exact.failures", "outputs.joint_exact.samples",
                    "outputs.joint_verdict.worst_case", "outputs.joint_verdict.statistical_range",
                    "outputs.allocation.outputs.*.alone")


def _pattern(keys) -> re.Pattern:
    """The dotted keys, '*' a list index; each output's own document's keys under
    ``outputs.runs.N.document.``, the worst output's at the top."""
    one = "|".join(re.escape(k).replace(r"\*", r"\d+") for k in ONE_OUTPUT_NOT_HELD)
    several = "|".join(re.escape(k).replace(r"\*", r"\d+") for k in keys)
    return re.compile(rf"^(?:(?:outputs\.runs\.\d+\.document\.)?(?:{one})|{several})$")


NOT_HELD = _pattern(SEVERAL_NOT_HELD)
LATER_DESIGN_POINT = re.compile(r"^(.*\.)?rare_yield\.(below|above)\.design_points\.[1-9]\d*\.")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("outputs-readback")
    found = {}
    for name, sample in SAMPLE_FILES.items():
        result = api.load(SAMPLES / sample).run_outputs(samples=20_000, seed=3,
                                                        rare_yield=name in RARE or None)
        written = result.write(folder / f"{name}.results.xlsx")
        path = folder / f"{name}.json"
        path.write_text(result.to_json(), encoding="utf-8")
        found[name] = {"document": json.loads(path.read_text(encoding="utf-8")), "json": path,
                       "workbook": written.path, "loaded": readback.load(written.path)}
    return found


def _compare(back, expected, path: str, held: list, absent: list) -> None:
    """Every key of ``expected`` in ``back``: equal (a number to 1e-12 relative, the cells
    keep 16 significant digits) or, where the workbook does not hold it, absent (or None);
    a key of ``expected`` that is None needs no cell. The keys compared go to ``held``,
    those absent to ``absent``."""
    if isinstance(expected, dict):
        assert isinstance(back, dict), path
        for key, value in expected.items():
            where = f"{path}{key}"
            if key not in back or back[key] is None and value is not None:
                if value is not None:
                    absent.append(where)
                continue
            if re.search(r"(^|\.)contributors$", where):  # the Pareto's order: by ID
                value = sorted(value, key=lambda c: c["id"])
                _compare(sorted(back[key], key=lambda c: c["id"]), value, f"{where}.", held,
                         absent)
            elif re.search(r"(^|\.)input$", where):   # the workbook names the file
                assert back[key] == Path(value).name, where
                held.append(where)
            else:
                _compare(back[key], value, f"{where}.", held, absent)
        return
    if isinstance(expected, list):
        assert isinstance(back, list) and len(back) == len(expected), path
        for i, (b, e) in enumerate(zip(back, expected)):
            _compare(b, e, f"{path}{i}.", held, absent)
        return
    where = path.rstrip(".")
    if isinstance(expected, float) or isinstance(expected, int) and not isinstance(expected,
                                                                                  bool):
        assert not isinstance(back, bool) and math.isclose(back, expected, rel_tol=1e-12,
                                                           abs_tol=1e-15), where
    else:
        assert back == expected, where
    held.append(where)


@pytest.mark.parametrize("name", SAMPLE_FILES)
def test_the_workbook_rebuilds_the_run_document(runs, name):
    document, loaded = runs[name]["document"], runs[name]["loaded"]
    back = loaded.document
    assert (loaded.kind, loaded.origin) == ("run", "workbook")
    assert layout.problems(json.loads(json.dumps(back, default=str))) == []
    held, absent = [], []
    _compare(back, document, "", held, absent)
    # of a rare-event side's design points the most probable is held; of several (the pin's
    # ring of offsets, tolalloc.rare) the count of the others is read back with a note
    assert not [k for k in held if LATER_DESIGN_POINT.match(k)]
    assert [k for k in absent if LATER_DESIGN_POINT.match(k)] or name not in RARE
    absent = [k for k in absent if not LATER_DESIGN_POINT.match(k)]
    # every key not rebuilt is one the workbook does not hold, named above
    assert [key for key in absent if not NOT_HELD.match(key)] == []
    # and no key named as not held is rebuilt (the list is not wider than the truth)
    assert [key for key in held if NOT_HELD.match(key)] == []
    section = document["outputs"]
    # the gearbox has a joint yield target and allocates jointly; the pin and the RV
    # stages neither; the pin has the rare-event yields of its outputs
    parts = [key for key in ("joint_verdict", "allocation", "joint_rare")
             if section[key] is not None]
    assert parts == {"gearbox": ["joint_verdict", "allocation"], "pin": ["joint_rare"],
                     "rv": []}[name]
    for key in ("rollup", "joint", "runs", *parts):
        assert any(k.startswith(f"outputs.{key}.") for k in held), key
    verdict = [f"outputs.joint_verdict.{k}" for k in ("status", "yield_target", "reason",
                                                       "yield_ci95.0")]
    allocation = [f"outputs.allocation.{k}" for k in ("status", "cost", "rows.0.lower",
                                                       "outputs.0.lower_margin")]
    # the joint numbers, the roll-up and every output's stack and yields are held
    for key in ("outputs.joint.yield", "outputs.joint.interval.0", "outputs.joint.interval.1",
                "outputs.joint.samples", "outputs.joint.worst",
                *(verdict if "joint_verdict" in parts else ()),
                *(allocation if "allocation" in parts else ()),
                *(f"outputs.rollup.{k}.{field}" for k in range(len(section["rollup"]))
                  for field in ("name", "status", "yield", "lower_limit", "upper_limit",
                                "joint_failure")),
                *(f"outputs.joint.failures.{entry['name']}" for entry in section["runs"]),
                *(f"outputs.runs.{i}.document.{field}" for i in range(len(section["runs"]))
                  for field in ("rss.mean", "rss.sigma", "worst_case.min", "worst_case.max",
                                "monte_carlo.yield", "monte_carlo.histogram.counts.0",
                                "verdict.yield", "verdict.yield_ci95.0",
                                "verdict.yield_ci95.1"))):
        assert key in held, key
    if name == "rv":  # each output's stage (1, 2 or total) is held
        assert [f"outputs.rollup.{k}.stage" for k in range(3)] == \
            [k for k in held if re.match(r"outputs\.rollup\.\d+\.stage$", k)]
        assert {r["stage"] for r in section["rollup"]} == {"1", "2", "total"}
    if name in RARE:  # every bound and each output's rate is held (compared above)
        assert sorted(k for k in held if k.startswith("outputs.joint_rare.")) == sorted(
            [f"outputs.joint_rare.{k}" for k in ("failure_low", "failure_high", "interval.0",
                                                  "interval.1", "confidence", "worst")]
            + [f"outputs.joint_rare.rates.{e['name']}" for e in section["runs"]])
    # the joint interval from the workbook's yield and samples alone: the Clopper-Pearson
    # interval of x = yield * n units inside every window of n (scipy's beta quantiles)
    joint = back["outputs"]["joint"]
    n = joint["samples"]
    x = round(joint["yield"] * n)
    expected = (stats.beta.ppf(0.025, x, n - x + 1) if x > 0 else 0.0,
                stats.beta.ppf(0.975, x + 1, n - x) if x < n else 1.0)
    assert joint["interval"] == pytest.approx(expected, rel=1e-9)
    # the roll-up's joint failure of each output is the joint run's (one number, two places)
    assert {r["name"]: r["joint_failure"] for r in back["outputs"]["rollup"]} == \
        joint["failures"]
    # the top of the document is the worst output's own run, with the run's warnings after
    # its own
    worst = next(e["document"] for e in back["outputs"]["runs"]
                 if e["name"] == back["outputs"]["rollup"][0]["name"])
    assert back["rss"] == worst["rss"]
    assert back["warnings"] == worst["warnings"] + back["outputs"]["warnings"]


def test_the_keys_not_held_are_said(runs):
    gearbox = runs["gearbox"]
    absent: list = []
    _compare(gearbox["loaded"].document, gearbox["document"], "", [], absent)
    several = [key for key in absent if key.startswith("outputs.")
               and not key.startswith("outputs.runs.")]
    # the gearbox's rows are normal: its exact joint yield's shares are not in the workbook;
    # the other keys of SEVERAL_NOT_HELD are None in its run (nothing to hold): each output
    # can be met alone, and a joint verdict has no worst case or statistical range
    assert several == ["outputs.joint_exact.samples", "outputs.joint_exact.failures"]
    section = gearbox["document"]["outputs"]
    assert [o["alone"] for o in section["allocation"]["outputs"]] == [None, None]
    assert (section["joint_verdict"]["worst_case"],
            section["joint_verdict"]["statistical_range"]) == (None, None)
    assert ("The results workbook of several outputs does not hold the exact joint yield's "
            "share outside each output's window nor the joint allocation's note on an output "
            "that cannot be met alone (the run's JSON document has them).") \
        in gearbox["loaded"].notes
    # the formula sample has neither an exact joint yield nor a joint allocation: no such note
    pin = runs["pin"]
    assert pin["document"]["outputs"]["joint_exact"] is None
    assert not any("several outputs does not hold" in note for note in pin["loaded"].notes)


def _keys(html: str) -> list[tuple[str, float]]:
    """The (data-key, data-value) pairs from the roll-up to the first output's section."""
    part = html[html.index('id="rollup"'):html.index('<section class="output"')]
    return [(k, float(v)) for k, v in re.findall(r'data-key="([^"]+)" data-value="([^"]+)"',
                                                 part)]


@pytest.mark.parametrize("name", SAMPLE_FILES)
def test_the_report_of_the_workbook_shows_the_joint_sections(runs, name):
    html = render_html(runs[name]["workbook"])
    of_json = render_html(runs[name]["json"])
    # the workbook's page: every number the rebuilt document's, by its key
    assert check_numbers(number_spans(html), runs[name]["loaded"].document) > 100
    # the roll-up, the joint yield and verdict, the joint allocation: the same numbers under
    # the same keys, in the same order, as the report of the JSON (to the cells' 16 digits)
    shown, expected = _keys(html), _keys(of_json)
    assert [k for k, _ in shown] == [k for k, _ in expected]
    assert len(shown) > 20
    for (key, value), (_, want) in zip(shown, expected):
        assert value == pytest.approx(want, rel=1e-12, abs=1e-15), key
    for pattern in (r'<tr data-output="([^"]+)"', r'class="status status-([a-z-]+)"',
                    r'data-worst="([^"]+)"', r'data-joint-verdict="([^"]+)"',
                    r'<section class="output" id="(output-\d+)" data-output="([^"]+)"'):
        assert re.findall(pattern, html) == re.findall(pattern, of_json), pattern
    section = runs[name]["document"]["outputs"]
    assert f"Roll-up of the {len(section['rollup'])} outputs" in html
    if section["allocation"] is not None:
        assert 'class="joint-bands"' in html and 'class="joint-windows"' in html


def test_the_cli_reports_the_workbook(runs, tmp_path, capsys):
    out = tmp_path / "gearbox.html"
    assert main(["report", str(runs["gearbox"]["workbook"]), "-o", str(out)]) == 0
    captured = capsys.readouterr()
    assert f"wrote {out}" in captured.out
    assert "does not hold the exact joint yield's share" in captured.err
    assert 'data-rollup="1"' in out.read_text(encoding="utf-8")


def test_a_workbook_without_each_outputs_sheets_is_refused_with_the_way(runs, tmp_path,
                                                                        capsys):
    # a results workbook of several outputs written before each output's own sheets were
    # (or with them deleted): its Summary is the roll-up alone, which is not read as one run
    workbook = openpyxl.load_workbook(runs["gearbox"]["workbook"])
    for title in [t for t in workbook.sheetnames if t.startswith("Output ")]:
        workbook.remove(workbook[title])
    path = tmp_path / "old.results.xlsx"
    workbook.save(path)
    assert main(["report", str(path), "-o", str(tmp_path / "r.html")]) == 2
    error = capsys.readouterr().err
    first = runs["gearbox"]["document"]["outputs"]["rollup"][0]["name"]
    assert (f"is the results workbook of several outputs (an Outputs sheet) without output "
            f"'{first}''s own sheets ('Output N Summary', ...") in error
    assert "`tolalloc run INPUT.xlsx --report REPORT.html`" in error
    assert not (tmp_path / "r.html").exists()
