"""The HTML / PDF report of a workbook with several outputs (tolalloc.htmlreport on a run
document with an ``outputs`` section): the roll-up, worst first, the joint yield, the joint
allocation, then each output's own sections. Every number is the JSON document's (checked
by its key and, for the roll-up, against each output's own document found by name); the page
is opened in headless Chromium and rendered to PDF."""
from __future__ import annotations

import json
import re
import subprocess
from datetime import datetime
from pathlib import Path

import pytest

from tolalloc import api
from tolalloc import document as layout
from tolalloc.cli import main
from tolalloc.htmlreport import formatting, render_html, write_report
from test_htmlreport import (assert_margin_clear, assert_not_blank, browser,  # noqa: F401
                             check_numbers, check_page, number_spans, open_page, pdf_tools)

ROOT = Path(__file__).resolve().parents[1]
GEARBOX = ROOT / "samples" / "gearbox-end-play-and-seal-gap.xlsx"
NOW = datetime(2026, 1, 2, 3, 4)


@pytest.fixture(scope="module")
def gearbox(tmp_path_factory):
    folder = tmp_path_factory.mktemp("outputs-report")
    document = api.load(GEARBOX).run_outputs(samples=20_000, seed=3).to_dict()
    path = folder / "gearbox.json"
    path.write_text(json.dumps(document), encoding="utf-8")
    return {"document": document, "json": path}


def _section(html: str, start: str, end: str) -> str:
    return html[html.index(start):html.index(end, html.index(start))]


def test_every_number_of_the_rollup_is_the_documents(gearbox):
    document = gearbox["document"]
    assert layout.problems(json.loads(json.dumps(document))) == []   # joint_verdict included
    html = render_html(gearbox["json"], now=NOW)
    assert check_numbers(number_spans(html), document) > 100   # the whole page, by key
    rollup = _section(html, 'data-rollup="1"', "</table>")
    rows = re.findall(r'<tr data-output="([^"]+)"[^>]*>(.*?)</tr>', rollup, re.S)
    # one row per output, in the document's worst-first order
    assert [name for name, _ in rows] == [r["name"] for r in document["outputs"]["rollup"]]
    runs = {r["name"]: r["document"] for r in document["outputs"]["runs"]}
    labels = {"pass": "PASS", "at-risk": "AT RISK", "fail": "FAIL"}
    for (name, row), entry in zip(rows, document["outputs"]["rollup"]):
        own = runs[name]   # the output's own document, found by its name, not by the keys
        values = [float(v) for v in re.findall(r'data-value="([^"]+)"', row)]
        # window, mean, sigma, the yield as submitted with its interval, the allocated bands'
        # with its interval (the sample allocates), outside in the joint run: in that order
        submitted, allocated = own["verdict"], own["allocated_verdict"]
        assert (submitted["bands"], allocated["bands"]) == ("workbook", "allocated")
        assert values == [entry["lower_limit"], entry["upper_limit"], own["rss"]["mean"],
                          own["rss"]["sigma"], submitted["yield"], *submitted["yield_ci95"],
                          allocated["yield"], *allocated["yield_ci95"],
                          document["outputs"]["joint"]["failures"][name]]
        badges = re.findall(r'class="status status-[a-z-]+">([^<]+)<', row)
        assert badges == [labels[submitted["status"]], labels[allocated["status"]]]
        assert formatting.share(submitted["yield"]) in row
    joint = document["outputs"]["joint"]
    block = _section(html, 'data-joint="1"', "</section>")
    values = [float(v) for v in re.findall(r'data-value="([^"]+)"', block)]
    exact = document["outputs"]["joint_exact"]["yield"]
    # the sample's joint_yield_target 99.73 % (samples/build_samples.py): its verdict first
    verdict = document["outputs"]["joint_verdict"]
    assert verdict["yield_target"] == pytest.approx(0.9973)
    assert values == [verdict["yield_target"], joint["yield"], joint["confidence"],
                      *joint["interval"], joint["samples"], exact]
    assert f'data-joint-verdict="{verdict["status"]}"' in block
    assert f'>{labels[verdict["status"]]}</span> against the joint yield target' in block
    assert f'data-worst="{joint["worst"]}"' in block
    # then each output's own section, worst first, its numbers keyed into its own document
    sections = re.findall(r'<section class="output" id="(output-\d+)" data-output="([^"]+)"',
                          html)
    assert [name for _, name in sections] == [name for name, _ in rows]
    for anchor, name in sections:
        i = int(anchor.split("-")[1]) - 1
        assert document["outputs"]["runs"][i]["name"] == name
        part = html[html.index(f'id="{anchor}"'):]
        assert f'data-key="outputs.runs.{i}.document.worst_case.min"' in part


def test_the_joint_allocation_table_shows_old_and_new_bands(gearbox):
    document = gearbox["document"]
    html = render_html(gearbox["json"], now=NOW)
    allocation = document["outputs"]["allocation"]
    assert allocation["status"] == "optimal"
    table = _section(html, 'class="joint-bands"', "</table>")
    for j, row in enumerate(allocation["rows"]):
        for field in ("old_lower", "old_upper", "lower", "upper"):
            assert f'data-key="outputs.allocation.rows.{j}.{field}" data-value="' \
                   f'{float(row[field])!r}"' in table
    windows = _section(html, 'class="joint-windows"', "</table>")
    assert windows.count("<tr>") == 1 + len(allocation["outputs"])


def test_run_report_of_an_outputs_workbook(tmp_path, capsys):
    html, pdf = tmp_path / "gearbox.html", tmp_path / "gearbox.pdf"
    code = main(["run", str(GEARBOX), "--no-output", "--samples", "4000", "--seed", "1",
                 "--report", str(html)])
    out = capsys.readouterr().out
    assert code == 0 and f"wrote {html}" in out
    assert "Roll-up of the 2 outputs" in html.read_text(encoding="utf-8")
    assert not pdf.exists()


@pytest.mark.parametrize("width", [1200, 390])   # a desktop and a phone
def test_chromium_renders_the_outputs_report(browser, gearbox, tmp_path, width):
    path = tmp_path / "gearbox.html"
    write_report(gearbox["json"], path, now=NOW)
    page, requests = open_page(browser, path, width, tmp_path / f"gearbox-{width}.png")
    try:
        check_page(page, requests, path, gearbox["document"], width)
        names = page.evaluate("""() => Array.from(document.querySelectorAll(
            'table.rollup tbody tr')).map(r => r.dataset.output)""")
        assert names == [r["name"] for r in gearbox["document"]["outputs"]["rollup"]]
        # every roll-up row is drawn and its link leads to that output's section
        for name in names:
            row = page.locator(f'table.rollup tr[data-output="{name}"]')
            assert row.is_visible() and row.bounding_box()["height"] > 10
            target = row.locator("a").get_attribute("href")
            assert page.locator(f"section.output{target}").get_attribute("data-output") == name
    finally:
        page.close()
    assert_not_blank(tmp_path / f"gearbox-{width}.png")


def test_the_pdf_of_the_outputs_report(pdf_tools, gearbox, tmp_path):
    document = gearbox["document"]
    files = write_report(gearbox["json"], None, tmp_path / "gearbox.pdf", now=NOW)
    subprocess.run(["pdftoppm", "-r", "50", "-png", str(files.pdf), str(tmp_path / "page")],
                   check=True)
    pages = sorted(tmp_path.glob("page-*.png"))
    assert len(pages) == files.pages and files.pages >= 2
    for png in pages:
        assert_not_blank(png, 0.005)
        assert_margin_clear(png)
    first = subprocess.run(["pdftotext", "-f", "1", "-l", "1", "-layout", str(files.pdf), "-"],
                           check=True, capture_output=True, text=True).stdout
    assert "Roll-up of the 2 outputs" in first and "Joint yield" in first
    assert formatting.share(document["outputs"]["joint"]["yield"]) in first
    every = subprocess.run(["pdftotext", "-layout", str(files.pdf), "-"], check=True,
                           capture_output=True, text=True).stdout
    for entry in document["outputs"]["runs"]:
        assert f"Output {entry['name']}" in every


def test_the_what_if_of_yields_near_one_is_a_row_a_scale(gearbox):
    html = render_html(gearbox["json"], now=NOW)
    for i, entry in enumerate(gearbox["document"]["outputs"]["runs"]):
        scale = entry["document"]["what_if"]["scale"]
        part = html[html.index(f'id="output-{i + 1}"'):]
        part = part[part.index('class="what-if"') - 40:part.index('class="halved"')]
        # the workbook's format gives a yield near 1 more than four decimals (99.9999999 %):
        # eleven of them side by side were wider than a page, so the table has a row a scale
        assert part.count('class="what-if"') == 1
        assert part.count("<tr") == len(scale) + 1  # the heading and a row a scale
        keys = re.findall(r'data-key="outputs\.runs\.\d+\.document\.what_if\.scale\.(\d+)\.yield"',
                          part)
        assert keys == [str(k) for k in range(len(scale))]   # every scale once, in order
