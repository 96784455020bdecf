"""The batch report (tolalloc.htmlreport on a batch output folder), checked as a person would.

Every number on the page carries its document key; each is checked against the batch
document and the inputs' own documents (as tests/test_htmlreport.py does for one run), and
the page is opened in headless Chromium and rendered to PDF.
"""
from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
from datetime import datetime
from pathlib import Path

import pytest

from tolalloc.batch import run_batch, write_summary_files
from tolalloc.cli import main
from tolalloc.pipeline import RunOptions

from tolalloc import htmlreport  # noqa: E402
from tolalloc.htmlreport import readback, render_html, write_report  # noqa: E402
from test_htmlreport import (assert_margin_clear, assert_not_blank, browser,  # noqa: E402,F401
                             check_numbers, check_page, number_spans, open_page, pdf_tools)

ROOT = Path(__file__).resolve().parents[1]
BASE_SET = ROOT / "samples" / "suppliers" / "base"
DESIGN = BASE_SET / "RV-40E-121-design.xlsx"
NOW = datetime(2026, 1, 2, 3, 4)


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    # The inputs sit in a folder with a long path, as they may on a user's machine: the page
    # quotes paths in its warnings, and a long one must wrap, not widen the page.
    folder = tmp_path_factory.mktemp("report")
    inputs = folder / ("SupplierFolderWithALongName" * 6) / "base"
    shutil.copytree(BASE_SET, inputs)
    out = folder / "out"
    result = run_batch([inputs], RunOptions(samples=4000), base=inputs / DESIGN.name, output=out,
                       combine=[f"{inputs / 'pins-acme.xlsx'}+{inputs / 'wheels-kurz.csv'}"],
                       replicates=40)
    write_summary_files(result, out)
    documents = {e.name: json.loads((out / f"{e.stem}.json").read_text(encoding="utf-8"))
                 for e in result.entries}
    return {"result": result, "out": out, "documents": documents}


def test_the_comparison_comes_first_ranked_with_verdicts_and_cpk_rows(batch):
    html = render_html(batch["out"], now=NOW)
    loaded = readback.load(batch["out"])
    assert check_numbers(number_spans(html), loaded.document) > 150
    comparison = html[html.index('id="comparison"'):html.index('<section class="file"')]
    names = re.findall(r'<tr[^>]*data-file="([^"]+)"', comparison)
    yields = {e.name: e.yield_ for e in batch["result"].entries}
    assert names == sorted(yields, key=yields.get)  # lowest yield first
    for name, document in batch["documents"].items():
        row = comparison[comparison.index(f'data-file="{name}"'):]
        row = row[:row.index("</tr>")]
        assert f'status-{document["verdict"]["status"]}' in row
        if document.get("as_measured"):  # the as-measured yield and its verdict beside it
            assert f'data-key="files.' in row and "as_measured.yield" in row
            assert f'status-{document["as_measured"]["verdict"]["status"]}' in row
    # rows below the Cpk target, with who makes them, as the documents say
    table = comparison[comparison.index("Rows below the Cpk target"):]
    flagged = re.findall(r'<tr class="limit"><td>([^<]+)</td><td class="id">([^<]+(?:<wbr>[^<]*)*)'
                         r'</td><td>([^<]*)</td>', table)
    expected = {(name, r["id"], r["supplier"]) for name, d in batch["documents"].items()
                for r in (d.get("measured") or {}).get("rows", []) if r["cpk_ci95"][0] < 1.33}
    assert {(f, i.replace("<wbr>", ""), s) for f, i, s in flagged} == expected
    assert ("pins-acme.xlsx", "pin_radius_error", "Acme Pins") in expected
    assert 'data-figure="batch-yields"' in comparison
    assert 'data-figure="batch-measured-yields"' in comparison


def test_one_section_per_supplier_with_its_build_and_capability(batch):
    html = render_html(batch["out"], now=NOW)
    sections = html.split('<section class="file"')[1:]
    assert len(sections) == len(batch["result"].entries)
    for section in sections:
        name = re.match(r' id="[^"]+" data-file="([^"]+)"', section).group(1)
        document = batch["documents"][name]
        assert "Built from" in section and document["build"]["base"]["path"] in section
        for row in document["build"]["rows"]:
            if row["from"] != "base":
                assert f"<td>{row['from']}</td><td class=\"nowrap\">{row['cell']}</td>" in section
        measured = (document.get("measured") or {}).get("rows") or []
        if measured:
            table = section[section.index('class="measured"'):]
            table = table[:table.index("</table>")]
            assert table.count("<tr") == len(measured) + 1
            assert table.count('<tr class="limit">') == sum(r["cpk_ci95"][0] < 1.33
                                                            for r in measured)
            assert "As toleranced and as measured" in section
        assert 'data-figure="histogram"' in section
    # the traceability block names the base, the supplier sheets and the measurement files
    trace = html[html.index('id="traceability"'):]
    for name in ("RV-40E-121-design.xlsx", "pins-acme.xlsx", "pins-acme.measured.csv",
                 "wheels-kurz.csv", "wheels-lotus.xlsx"):
        assert name in trace
    base = batch["documents"]["pins-acme.xlsx"]["batch"]["files"][0]
    assert base["sha256"] in trace


def test_the_batch_result_and_the_folder_give_the_same_page(batch):
    """In the same run (the BatchResult, whose inputs' documents are in its folder) and later
    from the folder a colleague sent: the same report."""
    from_result = render_html(batch["result"], now=NOW)
    from_folder = render_html(batch["out"], now=NOW)

    def body(html):  # the traceability block says where the page was made from
        return html[:html.index('id="traceability"')]

    assert body(from_result) == body(from_folder)
    assert check_numbers(number_spans(from_result),
                         readback.load(batch["result"]).document) > 150


def test_batch_report_from_the_command_line(tmp_path, capsys):
    out, report = tmp_path / "out", tmp_path / "batch.html"
    code = main(["batch", "--base", str(DESIGN), str(BASE_SET / "wheels-kurz.csv"),
                 str(BASE_SET / "pins-acme.xlsx"), "-o", str(out), "--jobs", "1", "--samples",
                 "2000", "--bootstrap", "20", "--report", str(report)])
    assert code == 0 and f"wrote {report}" in capsys.readouterr().out
    html = report.read_text(encoding="utf-8")
    assert html.count('<section class="file"') == 2
    assert main(["report", str(out), "-o", str(tmp_path / "again.html")]) == 0
    assert (tmp_path / "again.html").read_text(encoding="utf-8").count(
        '<section class="file"') == 2


@pytest.mark.parametrize("width", [1100, 390])
def test_chromium_renders_the_batch_report(browser, batch, tmp_path, width):
    path = tmp_path / "batch.html"
    write_report(batch["out"], path, now=NOW)
    page, requests = open_page(browser, path, width, tmp_path / f"batch-{width}.png")
    try:
        check_page(page, requests, path, readback.load(batch["out"]).document, width)
        first = page.locator("table.comparison tbody tr").first.get_attribute("data-file")
        assert first == min(batch["result"].entries, key=lambda e: e.yield_).name
    finally:
        page.close()
    assert_not_blank(tmp_path / f"batch-{width}.png")


def test_pdf_of_the_batch_report(pdf_tools, batch, tmp_path):
    files = write_report(batch["out"], None, tmp_path / "batch.pdf", now=NOW)
    first = subprocess.run(["pdftotext", "-f", "1", "-l", "1", str(files.pdf), "-"],
                           check=True, capture_output=True, text=True).stdout
    assert "Supplier comparison" in first and "on the base design RV-40E-121-design.xlsx" in first
    # issue 20: a page for the comparison, about one per input (the four inputs took 19 pages
    # when each showed its whole run), the traceability after them
    entries = len(batch["result"].entries)
    assert 1 + entries <= files.pages <= 2 + math.ceil(1.25 * entries)
    # each input starts after the comparison, which is on page 1 alone
    second = subprocess.run(["pdftotext", "-f", "2", "-l", "2", str(files.pdf), "-"],
                            check=True, capture_output=True, text=True).stdout
    assert "Supplier comparison" not in second and "Built from" in second
    # no table or figure runs into the right margin (the comparison's Input column, with the
    # long paths of this batch, once reached 600 pt on a 595 pt page)
    subprocess.run(["pdftoppm", "-r", "50", "-png", str(files.pdf), str(tmp_path / "page")],
                   check=True)
    pages = sorted(tmp_path.glob("page-*.png"))
    assert len(pages) == files.pages
    for png in pages:
        assert_margin_clear(png)


def test_an_input_section_summarises_its_run_and_names_what_it_leaves_out(batch):
    """Each input of a batch on about a page: its verdict, numbers, histogram, Pareto and
    measured rows; the inputs table, the allocation, the what-if and the rest are named as
    being in the input's own report, whose JSON document is named."""
    html = render_html(batch["out"], now=NOW)
    for section in html[:html.index('id="traceability"')].split('<section class="file"')[1:]:
        name = re.match(r' id="[^"]+" data-file="([^"]+)"', section).group(1)
        document = batch["documents"][name]
        assert "data-verdict=" in section and 'data-figure="histogram"' in section
        assert 'data-figure="pareto"' in section
        for left_out in ('class="contributors"', 'class="allocation"', 'class="what-if"',
                         'data-figure="stages"', 'data-figure="profile"'):
            assert left_out not in section
        note = re.search(r'<p class="note more-in-own-report">([^<]*)<code>tolalloc report '
                         r'([^<]+)</code>', section)
        assert note, name
        assert note.group(1).startswith("The inputs table, the allocation, the what-if, "
                                        "the stages")
        # the document the batch wrote for this input (summary.json's "json")
        item = next(f for f in json.loads((batch["out"] / "summary.json").read_text(
            encoding="utf-8"))["files"] if f["name"] == name)
        assert note.group(2) == item["json"] and (batch["out"] / item["json"]).exists()
        assert document["contributors"]


@pytest.fixture(scope="module")
def copies(tmp_path_factory):
    """Two copies of one supplier workbook under two names: the same numbers (the workbook
    sets its own seed), so the same figures."""
    folder = tmp_path_factory.mktemp("copies")
    source = ROOT / "samples" / "suppliers" / "RV-40E-121-supplier-A.xlsx"
    inputs = []
    for name in ("first.xlsx", "second.xlsx"):
        shutil.copyfile(source, folder / name)
        inputs.append(folder / name)
    out = folder / "out"
    result = run_batch([str(p) for p in inputs], RunOptions(samples=3000), output=out)
    write_summary_files(result, out)
    return out


def test_a_figure_shown_twice_is_written_once(copies, tmp_path):
    html = render_html(copies, now=NOW)
    sections = html.split('<section class="file"')[1:]
    assert len(sections) == 2
    # both sections show the histogram and the Pareto, from the style sheet: each SVG once
    shared = []
    for section in sections:
        found = re.findall(r'data-figure="(histogram|pareto)">\s*<div class="shared-figure '
                           r'(figure-\d+)" role="img" aria-label="[^"]+"><span></span></div>',
                           section)
        assert [kind for kind, _ in found] == ["histogram", "pareto"]
        shared.append([name for _, name in found])
    assert shared[0] == shared[1]
    images = re.findall(r"data:image/svg\+xml;base64,[A-Za-z0-9+/=]+", html)
    assert len(images) == len(set(images)) == 3   # the comparison's, the histogram, the Pareto
    for name in shared[0]:
        assert html.count(f".{name} {{ background-image: url(\"data:image/svg+xml;base64,") == 1


def test_chromium_and_the_pdf_draw_a_shared_figure_in_each_place(browser, pdf_tools, copies,
                                                                 tmp_path):
    path = tmp_path / "copies.html"
    files = write_report(copies, path, tmp_path / "copies.pdf", now=NOW)
    page, requests = open_page(browser, path, 1000, tmp_path / "copies.png")
    try:
        boxes = page.evaluate("""() => Promise.all(Array.from(
            document.querySelectorAll('.shared-figure')).map(e => {
              const r = e.getBoundingClientRect();
              const url = getComputedStyle(e).backgroundImage.slice(5, -2);
              const image = new Image();
              image.src = url;
              return image.decode().then(() => ({width: r.width, height: r.height,
                  ratio: image.naturalHeight / image.naturalWidth}));
            }))""")
    finally:
        page.close()
    assert len(boxes) == 4
    for box in boxes:   # the box has the image's own proportions (the span's padding)
        assert box["width"] > 300 and box["height"] == pytest.approx(
            box["width"] * box["ratio"], abs=1.5)
    import weasyprint

    # the page the PDF is made from: its figures PNG, the shared ones sized from the PNG's
    # own pixels (render.py _shared_figures)
    page = render_html(copies, now=NOW, raster=True)
    assert "image/svg" not in page and page.count("background-image: url(\"data:image/png") == 2
    document = weasyprint.HTML(string=page).render()
    drawn = []

    def walk(box):
        element = getattr(box, "element", None)
        if element is not None and "shared-figure" in (element.get("class") or "") and \
                box.element_tag == "div" and box.height > 0:
            drawn.append((box.background.layers[0].image is not None,
                          box.height / box.width))
        for child in getattr(box, "children", []):
            walk(child)

    for pdf_page in document.pages:
        walk(pdf_page._page_box)
    assert [image for image, _ in drawn] == [True] * 4 and files.pages >= 2
    # in the PDF written, each input's histogram and Pareto are the same two image objects
    # (written once, drawn twice): five images drawn, three objects
    listing = subprocess.run(["pdfimages", "-list", str(files.pdf)], check=True,
                             capture_output=True, text=True).stdout
    images = [line.split() for line in listing.splitlines()[2:] if line.split()[2] == "image"]
    assert len(images) == 5 and len({row[10] for row in images}) == 3
    # each box has its image's proportions: the histogram made 4.8 x 2.7 in, 960 x 540
    # pixels; the Pareto's height grows with its rows
    assert (int(images[1][3]), int(images[1][4])) == (960, 540)   # 200 dpi
    ratios = [int(row[4]) / int(row[3]) for row in images[1:3]]
    assert [ratio for _, ratio in drawn] == pytest.approx(ratios * 2, rel=1e-3)


def test_an_inputs_pareto_prints_as_wide_as_its_column(pdf_tools, tmp_path):
    """In the batch PDF an input's Pareto (a row a label) prints as wide as its half of the
    text, not 42 mm tall as the input's histogram: its 8 pt labels print at about 6 pt (at
    42 mm, 3 pt); so does a Pareto two inputs share (drawn from the style sheet)."""
    folder = tmp_path / "in"
    folder.mkdir()
    suppliers = ROOT / "samples" / "suppliers"
    for name, source in (("first.xlsx", "RV-40E-121-supplier-A.xlsx"),
                         ("second.xlsx", "RV-40E-121-supplier-A.xlsx"),
                         ("third.xlsx", "RV-40E-121-supplier-B.xlsx")):
        shutil.copyfile(suppliers / source, folder / name)
    out = tmp_path / "out"
    result = run_batch([str(folder / n) for n in ("first.xlsx", "second.xlsx", "third.xlsx")],
                       RunOptions(samples=3000), output=out)
    write_summary_files(result, out)
    files = write_report(out, pdf_path=tmp_path / "batch.pdf", now=NOW)
    listing = subprocess.run(["pdfimages", "-list", str(files.pdf)], check=True,
                             capture_output=True, text=True).stdout
    # page num type width height color comp bpc enc interp object ID x-ppi y-ppi ...
    images = [line.split() for line in listing.splitlines()[2:] if line.split()[2] == "image"]
    # after the comparison (page 1): each input's histogram (made 4.8 x 2.7 in, 960 x 540
    # pixels at 200 dpi) and Pareto (4.8 in wide, taller with its 16 rows)
    paretos = [row for row in images if int(row[0]) > 1 and (row[3], row[4]) != ("960", "540")]
    assert len(paretos) == 3 and len({row[10] for row in paretos}) == 2   # the copies' once
    # a column: 49 % of the A4 text width, 210 - 2 x 13 mm (report.css .figrow, @page)
    column_in = 0.49 * (210 - 2 * 13) / 25.4                       # 3.55 in
    for row in paretos:
        assert int(row[3]) == 960
        assert int(row[12]) == pytest.approx(960 / column_in, abs=1.5)     # 270 pixels an inch
        # a tick label drawn 8 pt tall at 200 dpi (plots._STYLE, PDF_DPI) prints at
        # 8 x 200 / ppi pt
        assert 8 * 200 / int(row[12]) > 5.5
