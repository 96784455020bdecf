"""The run and batch documents defined once (tolalloc.document): the schema generated from
the sections, every sample's document fits it, documents of another version, and documents
read back for a report that do not fit it (refused with their JSON path, never a crash)."""
import copy
import itertools
import json
import os
import re
import resource
import shutil
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tolalloc import document as layout
from tolalloc.cli import main
from tolalloc.htmlreport.readback import load

ROOT = Path(__file__).resolve().parents[1]
BEFORE = ROOT / "tests" / "data" / "documents-before"
SAMPLES = ("RV-40E-121", "motor-assembly-gap", "pin-in-bore")
#: keys whose value changes from run to run or machine to machine
VOLATILE = {"written", "version"}
#: a SHA-256 anywhere (a key's value or a summary table's cell): a sample's bytes change
#: whenever the template gains a Settings row (samples/build_samples.py rebuilds them), its
#: numbers must not
SHA256 = re.compile(r"\A[0-9a-f]{64}\Z")


def _stored(name: str) -> dict:
    return json.loads((BEFORE / name).read_text())


def _normalised(value, out: Path | None = None, root: Path = ROOT):
    """Paths as the stored copies spell them: relative to the repository (or the folder
    ``root`` that holds the inputs' copies), OUT for the batch's output folder; the volatile
    keys dropped."""
    if isinstance(value, dict):
        return {k: _normalised(v, out, root) for k, v in value.items() if k not in VOLATILE}
    if isinstance(value, list):
        return [_normalised(v, out, root) for v in value]
    if isinstance(value, str):
        if SHA256.match(value):
            return "SHA256"
        if out is not None:
            value = value.replace(str(out), "OUT")
        return value.replace(f"{root}/", "")
    return value


def _before_and_now(before: dict, now: dict, out: Path | None = None,
                    root: Path = ROOT) -> tuple[dict, dict]:
    """The stored document and the current one with the intentional additions of document
    version 1 checked and taken out (``document_version``; ``errors`` beside ``warnings``)."""
    now = _normalised(now, out, root)
    assert now.pop("document_version") == layout.DOCUMENT_VERSION
    if "contributors" in now:  # a run document: the design errors have their own list
        _take_out_review_keys(now)
        assert now.pop("errors") == [
            w[len(layout.LEGACY_ERROR_PREFIX):] for w in before.get("warnings", [])
            if w.startswith(layout.LEGACY_ERROR_PREFIX)]
    return _normalised(before), now


#: keys the report as a design review added (issue 20): checked for their type here, then
#: taken out of the comparison with the documents of before
REVIEW_CONTRIBUTOR_KEYS = ("description", "band_written", "sensitivity_from")
REVIEW_KEYS = ("reading_notes", "what_if", "title_block")


def _take_out_review_keys(document: dict) -> None:
    for contributor in document["contributors"]:
        assert contributor.pop("sensitivity_from") in ("sheet", "formula", "geometry")
        for key in REVIEW_CONTRIBUTOR_KEYS:
            contributor.pop(key, None)
    assert isinstance(document.pop("reading_notes"), list)
    document.pop("what_if", None)
    document.pop("title_block", None)
    # a measured row's values and the parts outside its limits (the report's capability
    # section): one value per part, the shares within [0, 1] or null for an open side
    measured = document.get("measured")
    for row in measured.get("rows") or [] if isinstance(measured, dict) else []:
        assert len(row.pop("values")) == row["n"]
        tails = row.pop("tails")
        assert set(tails) == {"observed", "expected_overall", "expected_within", "expected_fit"}
        assert all(share is None or 0 <= share <= 1 for side in tails.values() if side
                   for share in side.values())
    for entry in document.get("files", []):
        if isinstance(entry.get("document"), dict):
            _take_out_review_keys(entry["document"])


def _differences(now, before, path: str = "") -> list[str]:
    """Where ``now`` and ``before`` differ (JSON paths): numbers within 1e-5 relative (or
    1e-12 absolute) count as the same. The copies were written on the newest numpy / scipy;
    the lowest declared versions sum and round in another order, in the last bits. The
    sampler's arithmetic is float32 (tolalloc.distributions), and numpy's float32 sin, cos
    and log take another SIMD path on another CPU, equal to an ulp or two: on an AVX2
    machine (numpy's X86_V3, no X86_V4 / AVX-512) against the one the copies were written
    on (where the suite passed to 1e-9), the RV sample's Monte Carlo minimum moved by 4.5e-7
    of itself, and a part moved across a limit changed the standard deviation of an
    as-measured bootstrap's yields by 2.0e-6 of itself. Likewise a
    histogram's counts are the same when they add up to the same total and their running
    sums are within 2 of each other: a sample moved across a bin edge (one of the
    as-measured histogram of pins-acme.json did)."""
    if path.endswith(".histogram.counts") and isinstance(now, list) and isinstance(before, list):
        running = [abs(a - b) for a, b in zip(itertools.accumulate(now),
                                              itertools.accumulate(before))]
        return [] if len(now) == len(before) and sum(now) == sum(before) and max(
            running, default=0) <= 2 else [f"{path}: {now!r}, before {before!r}"]
    if isinstance(now, dict) and isinstance(before, dict):
        if now.keys() != before.keys():
            return [f"{path}: keys {sorted(now.keys() ^ before.keys())}"]
        return [d for k in now for d in _differences(now[k], before[k], f"{path}.{k}")]
    if isinstance(now, list) and isinstance(before, list):
        if len(now) != len(before):
            return [f"{path}: {len(now)} items, before {len(before)}"]
        return [d for i, (a, b) in enumerate(zip(now, before))
                for d in _differences(a, b, f"{path}[{i}]")]
    numbers = (int, float)
    if (isinstance(now, numbers) and isinstance(before, numbers)
            and not isinstance(now, bool) and not isinstance(before, bool)):
        return [] if now == pytest.approx(before, rel=1e-5, abs=1e-12) else [
            f"{path}: {now!r}, before {before!r}"]
    return [] if now == before else [f"{path}: {now!r}, before {before!r}"]


def _json(capsys, argv) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


# ---------------------------------------------------------------------------------------------
# the schema
# ---------------------------------------------------------------------------------------------

def test_the_schema_is_generated_from_the_sections():
    schema = layout.json_schema()
    json.dumps(schema)  # plain JSON
    definitions = schema["$defs"]
    assert schema["required"] == ["contributors", "limits"]
    assert set(schema["properties"]) == set(layout.RunDocument.__annotations__)
    # a closed section lists its keys, "yield" (a Python keyword) among them
    monte_carlo = definitions["MonteCarlo"]
    assert monte_carlo["additionalProperties"] is False
    assert {"yield", "yield_ci95", "histogram"} <= set(monte_carlo["properties"])
    counts = definitions["Histogram"]["properties"]["counts"]
    assert counts["maxItems"] == layout.MAX_HISTOGRAM_BINS == 10_000
    interval = definitions["Verdict"]["properties"]["yield_ci95"]["anyOf"][0]
    assert (interval["minItems"], interval["maxItems"]) == (2, 2)
    # a model's own diagnostics stay open
    assert definitions["Profile"]["additionalProperties"] is True


def test_every_problem_is_named_by_its_json_path():
    doc = layout.upgrade(_stored("run-motor-assembly-gap.json"))
    assert layout.problems(doc) == []
    bad = copy.deepcopy(doc)
    bad["monte_carlo"]["histogram"]["counts"] = [1] * 1_000_000
    bad["monte_carlo"]["yeild"] = 0.5
    bad["limits"]["upper"] = float("nan")
    bad["contributors"][1]["cp"] = "high"
    bad["verdict"]["yield_ci95"] = [0.9]
    del bad["contributors"][0]["id"]
    bad["submitted_monte_carlo"] = copy.deepcopy(doc["monte_carlo"])
    bad["submitted_monte_carlo"]["histogram"]["edges"][0] = None
    bad["submitted_monte_carlo"]["histogram"]["counts"][0] = -1
    assert layout.problems(bad) == [  # in the document's order
        "verdict.yield_ci95: expected at least 2 ends, found 1",
        "limits.upper: expected a finite number, found nan (tolalloc writes a value it could "
        "not compute as null)",
        "contributors.0: the key 'id' is missing",
        "contributors.1.cp: expected a number or null, found a text ('high')",
        "monte_carlo.histogram.counts: expected at most 10,000 bins, found 1,000,000",
        "monte_carlo.yeild: not a key of this document (a newer tolalloc's, or a misspelling)",
        "submitted_monte_carlo.histogram.edges.0: expected a number, found null",
        "submitted_monte_carlo.histogram.counts.0: expected a number of at least 0 (a count), "
        "found an integer (-1)",
    ]


def test_every_key_the_report_view_reads_is_a_key_of_the_document():
    # the dotted paths the HTML report names its numbers by (htmlreport/view.py keyed(...)):
    # a misspelt key there would show a dash where the document has a number
    import re

    source = (ROOT / "tolalloc" / "htmlreport" / "view.py").read_text()
    paths = sorted(set(re.findall(r'keyed\("([a-z0-9_.]+)"', source)))
    assert len(paths) > 50
    entry_keys = ("yield", "yield_ci95.0", "yield_ci95.1", "samples")  # a batch entry's own
    unknown = [p for p in paths if not layout.defines(p)
               and not (p in entry_keys and layout.defines(p, layout.BatchEntry))]
    assert unknown == []
    assert not layout.defines("monte_carlo.yeild") and not layout.defines("limits.upper.x")
    assert layout.defines("profile.paper_comparison.anything")  # an open section


def test_a_batch_document_fits_its_schema():
    for name in ("batch-base.json", "batch-whole.json", "batch-base-out/summary.json"):
        assert layout.problems(_stored(name), layout.BatchDocument) == []
    entry = _stored("batch-base.json")
    entry["files"][0]["document"] = {"limits": {"lower": 0, "upper": 1}, "contributors": 3}
    assert layout.problems(entry, layout.BatchDocument) == [
        "files.0.document.contributors: expected a list, found an integer (3)"]


# ---------------------------------------------------------------------------------------------
# the samples' documents: they fit, and are those of before the document had a schema
# (a regression guard of behaviour, not a verification of the numbers: the stored copies
# are what tolalloc wrote before document version 1, tests/data/documents-before/README.md)
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("sample", SAMPLES)
def test_a_sample_run_document_fits_and_is_unchanged(capsys, sample):
    doc = _json(capsys, ["run", str(ROOT / "samples" / f"{sample}.xlsx"), "--json",
                         "--no-output"])
    assert layout.problems(doc) == []
    before, now = _before_and_now(_stored(f"run-{sample}.json"), doc)
    if now["model"] == "formula":
        _simulated_statistics(before, now)
        _formula_allocation(before, now)
    assert _differences(now, before) == []


def _simulated_statistics(before: dict, now: dict) -> None:
    """Issue 21: a formula not linear over its bands (the pin-in-bore's kink) takes mean,
    sigma, Cp / Cpk and the predicted yield from its Monte Carlo, the first-order numbers kept
    as ``statistical.linearised``: checked, then the stored numbers put back to compare the
    rest."""
    statistical = now["statistical"]
    assert statistical["basis"] == "monte-carlo" and statistical["nonlinearity"]
    assert statistical["linearised"] == before["statistical"]
    assert now["nonlinear"].pop("nonlinearity") == statistical["nonlinearity"]
    assert now["mean"]["total"] == now["rss"]["mean"] == statistical["mean"]
    assert now["rss"]["sigma"] == statistical["sigma"]
    for key in ("statistical", "mean", "rss", "modified_rss"):
        now[key] = before[key]
    for key in ("verdict", "allocated_verdict"):
        now[key]["statistical_range"] = before[key]["statistical_range"]


def _formula_allocation(before: dict, now: dict) -> None:
    """A formula's allocation says of a row kept for a zero slope that it has one (not that
    its band leaves the output unchanged), and its achieved numbers are the formula's own on
    the allocated bands: the true worst case the allocated verdict judges. Checked, then the
    stored ones put back to compare the rest."""
    from tolalloc.formula_model import ZERO_SLOPE

    allocation, stored = now.get("allocation"), before.get("allocation")
    if not allocation:
        return
    for row, was in zip(allocation["rows"], stored["rows"]):
        if row["at_limit"] == "zero-sensitivity":
            assert row["reason"] == ZERO_SLOPE
            row["reason"] = was["reason"]
    achieved, worst = allocation["achieved"], now["allocated_verdict"]["worst_case"]
    assert (achieved["worst_case_min"], achieved["worst_case_max"]) == (worst["min"], worst["max"])
    allocation["achieved"] = stored["achieved"]


@pytest.mark.parametrize("name, argv", [
    ("batch-base", ["--base", "samples/suppliers/base/RV-40E-121-design.xlsx",
                    "samples/suppliers/base", "--seed", "1"]),
    ("batch-whole", ["samples/suppliers/RV-40E-121-supplier-A.xlsx",
                     "samples/suppliers/RV-40E-121-supplier-B.xlsx",
                     "samples/suppliers/RV-40E-121-supplier-C.xlsx"])])
def test_a_sample_batch_documents_fit_and_are_unchanged(capsys, tmp_path, name, argv):
    # the sample workbooks as they were when the documents were stored (BEFORE/samples): a
    # batch derives each input's seed from its bytes, and samples/ is rebuilt whenever the
    # template gains a Settings row
    inputs = tmp_path / "inputs"
    shutil.copytree(BEFORE / "samples", inputs / "samples")
    argv = [a if a.startswith("-") or a == "1" else str(inputs / a) for a in argv]
    out = tmp_path / "out"
    doc = _json(capsys, ["batch", *argv, "-o", str(out), "--json"])
    assert layout.problems(doc, layout.BatchDocument) == []
    before, now = _before_and_now(_stored(f"{name}.json"), doc, out, inputs)
    assert _differences(now, before) == []
    # manifest.json (the batch folder's own record, written last) came after these copies
    written = sorted(p.name for p in out.glob("*.json") if p.name != "manifest.json")
    assert written == sorted(p.name for p in (BEFORE / f"{name}-out").glob("*.json"))
    for file in written:
        now = json.loads((out / file).read_text())
        section = layout.BatchDocument if file == "summary.json" else layout.RunDocument
        assert layout.problems(now, section) == [], file
        before, now = _before_and_now(_stored(f"{name}-out/{file}"), now, out, inputs)
        assert _differences(now, before) == [], file


# ---------------------------------------------------------------------------------------------
# documents of another version
# ---------------------------------------------------------------------------------------------

def test_a_document_of_version_0_is_read_back_with_its_errors(tmp_path):
    # before version 1 a design error was a warning starting "ERROR: "
    doc = _stored("run-motor-assembly-gap.json")
    assert "document_version" not in doc
    doc["warnings"] = ["ERROR: the nominal design interferes", "a reading"]
    path = tmp_path / "old.json"
    path.write_text(json.dumps(doc))
    loaded = load(path).document
    assert loaded["document_version"] == layout.DOCUMENT_VERSION
    assert loaded["errors"] == ["the nominal design interferes"]
    assert loaded["warnings"] == ["a reading"]
    assert json.loads(path.read_text()) == doc  # the input is not changed


def test_a_document_of_a_newer_version_is_refused(capsys, tmp_path):
    doc = layout.upgrade(_stored("run-motor-assembly-gap.json"))
    doc["document_version"] = layout.DOCUMENT_VERSION + 1
    path = tmp_path / "new.json"
    path.write_text(json.dumps(doc))
    assert main(["report", str(path), "-o", str(tmp_path / "r.html")]) == 2
    err = capsys.readouterr().err
    assert (f"document_version {layout.DOCUMENT_VERSION + 1} was written by a newer tolalloc"
            in err and f"reads document versions up to {layout.DOCUMENT_VERSION}" in err)
    assert not (tmp_path / "r.html").exists()


def test_a_results_workbook_of_a_newer_version_is_refused(tmp_path):
    import openpyxl

    out = tmp_path / "r.xlsx"
    shutil.copy(ROOT / "samples" / "motor-assembly-gap.xlsx", tmp_path / "in.xlsx")
    assert main(["run", str(tmp_path / "in.xlsx"), "-o", str(out)]) == 0
    assert load(out).document["document_version"] == layout.DOCUMENT_VERSION
    book = openpyxl.load_workbook(out)
    sheet = book["Summary"]
    cell = next(c for row in sheet.iter_rows() for c in row if c.value == "Document version")
    value = sheet.cell(cell.row, cell.column + 1)
    assert value.value == layout.DOCUMENT_VERSION
    value.value = layout.DOCUMENT_VERSION + 1
    book.save(out)
    with pytest.raises(Exception, match="document version 2 .*reads document versions up to 1"):
        load(out)


# ---------------------------------------------------------------------------------------------
# documents read back for a report that do not fit (issue 18 §1, §7)
# ---------------------------------------------------------------------------------------------

def test_a_million_bin_histogram_is_refused_at_once(capsys, tmp_path):
    doc = layout.upgrade(_stored("run-motor-assembly-gap.json"))
    doc["monte_carlo"]["histogram"] = {"edges": list(range(1_000_001)),
                                       "counts": [1] * 1_000_000}
    path = tmp_path / "big.json"
    path.write_text(json.dumps(doc))
    start = time.perf_counter()
    assert main(["report", str(path), "-o", str(tmp_path / "r.html")]) == 2
    assert time.perf_counter() - start < 10  # was over 120 s and 873 MB
    err = capsys.readouterr().err
    assert "monte_carlo.histogram.counts: expected at most 10,000 bins, found 1,000,000" in err
    assert "monte_carlo.histogram.edges: expected at most 10,001 bin edges" in err


def test_a_document_over_the_size_limit_is_refused_unread(capsys, monkeypatch, tmp_path):
    path = tmp_path / "doc.json"
    path.write_text(json.dumps(layout.upgrade(_stored("run-motor-assembly-gap.json"))))
    monkeypatch.setattr(layout, "MAX_DOCUMENT_BYTES", path.stat().st_size - 1)
    assert main(["report", str(path), "-o", str(tmp_path / "r.html")]) == 2
    assert f"{path.stat().st_size:,} bytes, more than a JSON document tolalloc reads back" \
        in capsys.readouterr().err


def test_deep_nesting_is_refused(capsys, tmp_path):
    path = tmp_path / "deep.json"
    path.write_text('{"limits": {"lower": 0, "upper": 1}, "contributors": [], "x": '
                    + "[" * 100_000 + "]" * 100_000 + "}")
    assert main(["report", str(path), "-o", str(tmp_path / "r.html")]) == 2
    assert "nested too deeply" in capsys.readouterr().err


def test_extreme_but_finite_numbers_are_reported(capsys, tmp_path):
    # issue 18 §7: a document may hold any finite number; the report formats them and leaves
    # out a figure it cannot draw (a histogram over +-1e308 has an infinite span)
    doc = layout.upgrade(_stored("run-motor-assembly-gap.json"))
    doc["limits"]["upper"] = 1e308
    doc["rss"]["mean"] = 1e-320
    doc["statistical"]["cp"] = doc["statistical"]["cpk"] = 1e-300
    doc["monte_carlo"]["std"] = 5e-324
    doc["monte_carlo"]["histogram"]["edges"][-1] = 1.7976931348623157e308
    doc["contributors"][0]["sigma"] = -1e308
    path = tmp_path / "extreme.json"
    path.write_text(json.dumps(doc))
    assert main(["report", str(path), "-o", str(tmp_path / "r.html")]) == 0
    html = (tmp_path / "r.html").read_text()
    assert 'data-key="limits.upper"' in html and 'data-key="statistical.cp"' in html
    assert "Histogram of the simulated output" not in html  # the histogram is not drawn
    assert "Pareto of the contributors" in html  # the other figures are


def test_a_share_to_a_digit_that_is_no_share_reads_as_a_plain_share():
    from tolalloc.formatting import percent, percent_to

    # the step of a bootstrap interval read back from a document: 0, negative, huge, NaN,
    # subnormal; the first four fall back to percent(), the last is a share above 0
    for step in (0.0, -0.001, 1e308, float("nan")):
        assert percent_to(0.745, step) == percent(0.745) == "74.5000%"
    assert percent_to(0.745, 0.001) == "74.5%"  # 0.001 of a share is 0.1 %: one decimal
    assert percent_to(0.5, 5e-324).startswith("50.000")


_ANY = st.one_of(
    st.none(), st.booleans(), st.integers(-2 ** 70, 2 ** 70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e-300, 1e-320, 5e-324, 1e99, 1e308, -1e308, 0.0, -0.0, 1.0, 1e-12]),
    st.text(max_size=30), st.lists(st.floats(), max_size=3),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=2))


def _paths(value, path=()):
    yield path
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _paths(item, path + (key,))
    elif isinstance(value, list):
        for i, item in enumerate(value[:3]):
            yield from _paths(item, path + (i,))


_FUZZED = [layout.upgrade(_stored(f"run-{s}.json")) for s in SAMPLES] + [
    layout.upgrade(_stored("batch-base-out/pins-acme.json"))]


#: CI's bounded count; TOLALLOC_FUZZ_EXAMPLES=2000 runs a longer campaign (README)
EXAMPLES = int(os.environ.get("TOLALLOC_FUZZ_EXAMPLES", "30"))


@settings(max_examples=EXAMPLES, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_a_mutated_document_is_reported_or_refused_never_a_crash(tmp_path_factory, data):
    """Wrong types, NaN, huge and tiny numbers, deleted keys in a sample's document: the
    report is written (exit 0) or refused (exit 2) with a message, never an internal error;
    the input is unchanged; memory stays bounded."""
    doc = copy.deepcopy(data.draw(st.sampled_from(_FUZZED)))
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from([p for p in _paths(doc) if p]))
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        if data.draw(st.booleans()) and isinstance(parent, dict):
            del parent[path[-1]]
        else:
            parent[path[-1]] = data.draw(_ANY)
    folder = tmp_path_factory.mktemp("fuzz")
    source = folder / "doc.json"
    source.write_text(json.dumps(doc))  # NaN and Infinity as Python writes them
    before = source.read_bytes()
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["report", str(source), "-o", str(folder / "r.html")])
    assert code in (0, 2, 3), err.getvalue()
    assert "internal error" not in err.getvalue() and "Traceback" not in err.getvalue()
    if code == 2:
        assert err.getvalue().startswith("tolalloc: error:")
    assert source.read_bytes() == before
    # the high-water mark of this process (kB on Linux): a sample report stays far below
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss < 2_000_000
