"""The HTML / PDF report (tolalloc.htmlreport), checked as a person would look at it.

Every run here is a real `tolalloc run` / `tolalloc batch` through cli.main on the shipped
samples, in tmp_path. The browser checks open the page in headless Chromium (Debian's
/usr/bin/chromium, driven by the `playwright` package: it reports every request the page
makes, the state of every image and the page's own numbers, and takes the screenshot; it uses
the installed Chromium, no browser download), the PDF checks go through WeasyPrint, pdftoppm
and pdftotext. They skip only outside CI when Chromium / Playwright / WeasyPrint are absent.
"""
from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import shutil
import subprocess
from datetime import datetime
from pathlib import Path

import pytest

from tolalloc.cli import main
from tolalloc.errors import InputError, OutputError

from tolalloc import htmlreport  # noqa: E402
from tolalloc.htmlreport import formatting, readback, render_html, write_report  # noqa: E402
from tolalloc.htmlreport.view import normal_statistics  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "samples"
NOW = datetime(2026, 1, 2, 3, 4)
CHROMIUM = "/usr/bin/chromium"
IN_CI = bool(os.environ.get("CI"))


def _run_json(argv: list[str]) -> dict:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    assert code in (0, 3), out.getvalue()[-2000:]
    return json.loads(out.getvalue())


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The JSON document and results workbook of `tolalloc run` on both samples."""
    folder = tmp_path_factory.mktemp("runs")
    result = {}
    for name, sample in (("rv", "RV-40E-121.xlsx"), ("linear", "motor-assembly-gap.xlsx")):
        workbook = folder / f"{name}.results.xlsx"
        document = _run_json(["run", str(SAMPLES / sample), "-o", str(workbook), "--json",
                              "--samples", "20000", "--seed", "11"])
        path = folder / f"{name}.json"
        path.write_text(json.dumps(document), encoding="utf-8")
        result[name] = {"document": document, "json": path, "workbook": workbook}
    return result


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    from tolalloc.batch import run_batch
    from tolalloc.pipeline import RunOptions

    folder = tmp_path_factory.mktemp("batch")
    files = sorted((SAMPLES / "suppliers").glob("*.xlsx"))
    summary = folder / "summary.xlsx"
    document = _run_json(["batch", *map(str, files), "-o", str(summary), "--json",
                          "--samples", "5000", "--seed", "3"])
    path = folder / "batch.json"
    path.write_text(json.dumps(document), encoding="utf-8")
    result = run_batch(files, RunOptions(samples=5000, seed=3))
    return {"document": document, "json": path, "summary": summary, "result": result,
            "folder": folder}


# ---------------------------------------------------------------------------------------------
# the page's numbers against the document
# ---------------------------------------------------------------------------------------------

def resolve(document, key: str):
    value = document
    for part in key.split("."):
        value = value[int(part)] if isinstance(value, list) else value[part]
    return value


_NUMBER = re.compile(r"^[\u2212+-]?[0-9][0-9,]*(\.[0-9]+)?( %)?$")  # never 5.2e+08


def check_shown(text: str, value: float, factor: float = 1.0) -> None:
    """The text is ``value * factor`` rounded to the decimals it shows (a percent is x100)."""
    text = text.strip()
    assert _NUMBER.match(text), f"not a plain number: {text!r}"
    percent = text.endswith("%")
    digits = text.rstrip(" %").replace(",", "").replace("\u2212", "-")
    shown = float(digits)
    decimals = len(digits.split(".")[1]) if "." in digits else 0
    expected = value * factor * (100 if percent else 1)
    assert abs(shown - expected) <= 0.5 * 10 ** -decimals * (1 + 1e-9) + 1e-12 * abs(expected), \
        (text, value)


def number_spans(html: str) -> list[dict]:
    """The data-key spans of a page (parsed from the HTML text, for the tests without a
    browser; the browser test reads the same from the rendered DOM)."""
    spans = []
    for match in re.finditer(r'<span class="num[^"]*"([^>]*)>([^<]*)</span>', html):
        attributes = dict(re.findall(r'(data-[a-z]+)="([^"]*)"', match.group(1)))
        spans.append({"attributes": attributes, "text": match.group(2)})
    return spans


def check_numbers(spans: list[dict], document: dict) -> int:
    """Every span with a data-key: its data-value is the document's value at that key and its
    text that value rounded. Returns how many were checked."""
    checked = 0
    for span in spans:
        attributes = span["attributes"]
        key = attributes.get("data-key")
        if key is None:
            continue
        value = resolve(document, key)
        assert value is not None, key
        assert float(attributes["data-value"]) == float(value), key
        factor = float(attributes.get("data-factor", "1"))
        if isinstance(value, (int, float)) and "data-derived" not in attributes or factor != 1:
            check_shown(span["text"], value, factor)
        checked += 1
    return checked


# ---------------------------------------------------------------------------------------------
# rounding rules
# ---------------------------------------------------------------------------------------------

def test_rounding_follows_the_workbook_formats():
    from tolalloc.formatting import percent_format

    # the workbook's yield format has 4 decimals (as the run summary), more near 0 or 1
    assert percent_format(0.99828) == "0.0000%" and formatting.share(0.99828) == "99.8280 %"
    assert formatting.share(0.9999996) == "99.99996 %"  # not 100.0000 %
    assert formatting.share(4e-7) == "0.00004 %"        # not 0.0000 %
    assert formatting.share(1.0) == "100 %" and formatting.share(0.0) == "0 %"  # exactly
    assert formatting.fixed(-0.00001) == "0.0000"       # tolalloc.formatting.fixed: no -0.0000
    assert formatting.fixed(1.28043) == "1.2804"
    assert formatting.ppm(1350.4) == "1,350" and formatting.ppm(0.004) == "0.004"
    assert formatting.ppm(0) == "0"
    assert formatting.band(-5.0000000004, "um") == "-5.000"
    assert formatting.band(0.0125, "mm") == "0.0125"
    assert formatting.change(-0.602) == "-60.2 %" and formatting.change(-1e-14) == "0.0 %"
    assert formatting.share(None) == formatting.DASH
    assert formatting.fixed(math.inf) == "\u221e"


def test_normal_statistics_reproduce_the_stack_and_scipy(runs):
    """Cp, Cpk and the tails from mean and sigma against tolalloc.stack.analyse's own values
    (the document's statistical part) and scipy's normal distribution."""
    scipy_stats = pytest.importorskip("scipy.stats")
    document = runs["rv"]["document"]
    statistical, limits = document["statistical"], document["limits"]
    stats = normal_statistics(statistical["mean"], statistical["sigma"], limits["lower"],
                              limits["upper"])
    assert stats["cp"] == pytest.approx(statistical["cp"], rel=1e-12)
    assert stats["cpk"] == pytest.approx(statistical["cpk"], rel=1e-12)
    assert (stats["below"] + stats["above"]) * 1e6 == pytest.approx(statistical["dpmo"],
                                                                     rel=1e-9)
    normal = scipy_stats.norm(statistical["mean"], statistical["sigma"])
    assert stats["below"] == pytest.approx(normal.cdf(limits["lower"]), rel=1e-9)
    assert stats["above"] == pytest.approx(normal.sf(limits["upper"]), rel=1e-9)
    assert normal_statistics(0.5, 0.0, 0, 1) is None


# ---------------------------------------------------------------------------------------------
# read back a results workbook
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["rv", "linear"])
def test_workbook_read_back_equals_the_json_document(runs, name):
    document = runs[name]["document"]
    loaded = readback.load(runs[name]["workbook"])
    back = loaded.document
    assert loaded.kind == "run" and loaded.origin == "workbook"

    def same(a, b, path):
        assert a == pytest.approx(b, rel=1e-12, abs=1e-15), path

    for path in ("limits.lower", "limits.upper", "nominal.total", "mean.total",
                 "at_mean_inputs.total", "worst_case.min",
                 "worst_case.max", "rss.mean", "rss.sigma", "rss.min", "rss.max", "rss.k",
                 "modified_rss.factor", "statistical.cp", "statistical.cpk",
                 "statistical.predicted_yield", "monte_carlo.yield", "monte_carlo.yield_ci95.0",
                 "monte_carlo.yield_ci95.1", "monte_carlo.below_lower",
                 "monte_carlo.above_upper", "monte_carlo.mean", "monte_carlo.std",
                 "monte_carlo.samples", "monte_carlo.failures", "seed"):
        same(resolve(back, path), resolve(document, path), path)
    assert back["unit"] == document["unit"] and back["model"] == document["model"]
    assert back["monte_carlo"]["bands"] == document["monte_carlo"]["bands"]
    histogram = document["monte_carlo"]["histogram"]
    assert back["monte_carlo"]["histogram"]["counts"] == histogram["counts"]
    assert back["monte_carlo"]["histogram"]["edges"] == pytest.approx(histogram["edges"],
                                                                      rel=1e-12)
    shares = {c["id"]: c for c in back["contributors"]}
    assert set(shares) == {c["id"] for c in document["contributors"]}
    for c in document["contributors"]:
        same(shares[c["id"]]["variance_share"], c["variance_share"], c["id"])
        same(shares[c["id"]]["sensitivity"], c["sensitivity"], c["id"])
        assert shares[c["id"]]["input_unit"] == c["input_unit"]
    assert back["allocation"]["status"] == document["allocation"]["status"]
    rows = {r["id"]: r for r in back["allocation"]["rows"]}
    for row in document["allocation"]["rows"]:
        for key in ("old_lower", "old_upper", "lower", "upper"):
            same(rows[row["id"]][key], row[key], f"{row['id']}.{key}")
        assert rows[row["id"]]["at_limit"] == (row["at_limit"] or None)
    if name == "rv":
        for stage, ends in document["worst_case"]["stages"].items():
            if stage != "total":  # the maxima are in the Summary's notes, 4 significant digits
                assert back["worst_case"]["stages"][stage]["max"] == pytest.approx(
                    ends["max"], rel=5e-4, abs=1e-12)
        profile = document["profile"]
        assert back["profile"]["curve"]["clearance"] == pytest.approx(
            profile["curve"]["clearance"], rel=1e-12)
        assert back["profile"]["phi"] == pytest.approx(profile["phi"], rel=1e-12)
        same(back["profile"]["equidistant_modification"], profile["equidistant_modification"],
             "profile")
    # the Summary's Verdict section: status, the sentence that says why, what decided it
    for key in ("status", "reason", "basis"):
        assert back["verdict"][key] == document["verdict"][key], key
    # the yield it judged with its 95 % interval (the Verdict yield 95 % low / high rows) and
    # how it was computed (the Yield row's note)
    for path in ("verdict.yield", "verdict.yield_ci95.0", "verdict.yield_ci95.1"):
        same(resolve(back, path), resolve(document, path), path)
    assert back["verdict"]["yield_method"] == document["verdict"]["yield_method"] is not None
    assert loaded.files[0].sha256 is not None


def test_a_moved_table_is_still_found(tmp_path, runs):
    """Tables are found by their header text: inserting rows and columns above and left of
    the Yield statistics does not change what is read."""
    import openpyxl

    path = tmp_path / "moved.xlsx"
    workbook = openpyxl.load_workbook(runs["linear"]["workbook"])
    workbook["Yield"].insert_rows(1, 3)
    workbook["Yield"].insert_cols(1, 2)
    workbook.save(path)
    back = readback.load(path).document
    # openpyxl keeps no cached values for formulas it saves, so compare a literal cell's
    assert back["monte_carlo"]["yield"] == runs["linear"]["document"]["monte_carlo"]["yield"]
    assert back["monte_carlo"]["histogram"]["counts"] == \
        runs["linear"]["document"]["monte_carlo"]["histogram"]["counts"]


def test_sources_that_are_not_results_are_refused_clearly(tmp_path):
    with pytest.raises(InputError, match="no tolalloc results"):
        readback.load(SAMPLES / "motor-assembly-gap.xlsx")
    with pytest.raises(InputError, match="no such file"):
        readback.load(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{not json", encoding="utf-8")
    with pytest.raises(InputError, match="not a readable JSON"):
        readback.load(tmp_path / "bad.json")
    (tmp_path / "error.json").write_text(json.dumps(
        {"error": {"type": "InputError", "exit_code": 2, "problems": ["Settings!B2: bad"]}}))
    with pytest.raises(InputError, match="Settings!B2: bad"):
        readback.load(tmp_path / "error.json")
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(InputError, match="expected a results workbook"):
        readback.load(tmp_path / "notes.txt")
    with pytest.raises(OutputError, match="Say where"):
        write_report({"limits": {}, "contributors": []})


# ---------------------------------------------------------------------------------------------
# the page, without a browser
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["rv", "linear"])
def test_page_numbers_equal_the_document(runs, name):
    document = runs[name]["document"]
    html = render_html(runs[name]["json"], now=NOW)
    checked = check_numbers(number_spans(html), document)
    assert checked > 40
    # the headline numbers are all there, each with its key
    keys = {s["attributes"].get("data-key") for s in number_spans(html)}
    expected = ["worst_case.min", "worst_case.max", "rss.min", "statistical.mean",
                "statistical.sigma", "statistical.cp", "statistical.cpk",
                "monte_carlo.yield_ci95.0", "monte_carlo.yield_ci95.1", "verdict.yield_target",
                "monte_carlo.below_lower", "monte_carlo.above_upper"]
    for key in expected:
        assert key in keys, key
    # with no failure in the samples only the interval's lower bound is known: no 100 %
    no_failure = document["monte_carlo"]["failures"] == 0
    assert ("monte_carlo.yield" in keys) != no_failure
    if no_failure:
        assert "no failure: &ge;" in html
    assert f'data-verdict="{document["verdict"]["status"]}"' in html
    # in order: verdict, yield, stack numbers, histogram, (stages,) Pareto, allocation
    order = ["data-verdict=", "Yield and parts per million", "Stack numbers",
             'data-figure="histogram"', 'data-figure="pareto"', "Traceability"]
    if name == "rv":
        order[4:4] = ['data-figure="stages"']
        order[-1:-1] = ["Tolerance allocation", 'data-figure="profile"']
    positions = [html.index(marker) for marker in order]
    assert positions == sorted(positions)


def test_page_is_self_contained_and_deterministic(runs):
    html = render_html(runs["rv"]["json"], now=NOW)
    assert html == render_html(runs["rv"]["json"], now=NOW)
    assert "<script" not in html.lower()
    assert not re.search(r"""(src|href)=["'](?!data:|#)""", html)   # images inline, links local
    assert not re.search(r"url\((?!#)", html)                       # no CSS resource
    assert "https://" not in html and "http://" not in html.replace("http://www.w3.org", "")
    images = re.findall(r'src="data:image/svg\+xml;base64,([^"]+)"', html)
    assert len(images) == 4                      # histogram, stages, Pareto, profile
    import base64

    for image in images:
        svg = base64.b64decode(image).decode()
        # the text as text (a glyph's outline per figure was most of its bytes), in DejaVu
        # Sans where the viewer has it, else Verdana, else its sans-serif
        assert "<text" in svg and not re.search(r'<path id="g', svg)  # no glyph outline
        # every font named ends with the fallbacks, whether matplotlib writes font-family
        # (3.8 and later) or the font shorthand (3.7: 'font: 8px 'DejaVu Sans'')
        fonts = re.findall(r"font(?:-family)?: ([^;}]*)", svg)
        assert fonts and all(font.endswith("'DejaVu Sans', Verdana, sans-serif")
                             for font in fonts if "DejaVu" in font)
        assert "<dc:date>" not in svg            # no date: same bytes for the same run
        assert "<!--" not in svg                 # no comment repeats a label's text


def test_a_figure_for_the_pdf_is_a_png_of_the_figures_size_at_its_dpi():
    """Issue 20: with ``dpi`` a figure is PNG bytes (WeasyPrint embeds a PNG; it draws an
    SVG's paths one by one in Python), as many pixels as inches times dpi (the histogram is
    made 4.8 x 2.7 in, plots._figure: at 100 dpi, 480 x 270 pixels)."""
    from tolalloc.htmlreport import plots

    png = plots.histogram([0.0, 0.25, 0.5, 0.75, 1.0], [3, 9, 7, 1], 0.1, 0.8, 0.45, 0.2,
                          "mm", "workbook", dpi=100)
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and png[12:16] == b"IHDR"
    # the IHDR chunk: width and height, 4 bytes each, big-endian (the PNG specification)
    assert (int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")) == (480, 270)
    assert png == plots.histogram([0.0, 0.25, 0.5, 0.75, 1.0], [3, 9, 7, 1], 0.1, 0.8, 0.45,
                                  0.2, "mm", "workbook", dpi=100)  # no date: the same bytes
    # IHDR's bit depth and colour type (bytes 24, 25): 8-bit truecolour, type 2, not type 6
    # with alpha (the PNG specification, 11.2.2): WeasyPrint writes an alpha channel into the
    # PDF as a second image, compressed again; the figure is opaque
    assert (png[24], png[25]) == (8, 2)
    # every pixel as the opaque image: the corner is the figure's white background
    from PIL import Image

    image = Image.open(io.BytesIO(png))
    assert image.mode == "RGB" and image.getpixel((0, 0)) == (255, 255, 255)


def test_the_histogram_draws_each_piece_in_its_colour_to_its_bins_count(monkeypatch):
    """The histogram's pixels against its definition: a bin across a limit is split there,
    each piece as tall as its bin's count, blue inside the window and red outside it, the
    figure's background above every piece (read through the axes' own data-to-pixel map)."""
    from PIL import Image

    from tolalloc.htmlreport import plots

    drawn = []
    image_of = plots._image
    monkeypatch.setattr(plots, "_image", lambda figure, dpi: drawn.append(figure)
                        or image_of(figure, dpi))
    edges, counts, lower, upper = [0.0, 0.25, 0.5, 0.75, 1.0], [3, 9, 7, 1], 0.1, 0.8
    png = plots.histogram(edges, counts, lower, upper, None, None, "mm", dpi=100)
    image = Image.open(io.BytesIO(png)).convert("RGB")
    ax = drawn[0].axes[0]

    def colour_at(x, y):
        """The most frequent colour of the 3 x 3 pixels at data point (x, y): a grid line
        (drawn above the bars) is one pixel wide."""
        px, py = ax.transData.transform((x, y))
        row = image.height - py
        seen = [image.getpixel((round(px) + i, round(row) + j))
                for i in (-1, 0, 1) for j in (-1, 0, 1)]
        return max(set(seen), key=seen.count)

    def rgb(colour):
        return tuple(int(colour[k:k + 2], 16) for k in (1, 3, 5))

    for x in (0.05, 0.2, 0.4, 0.6, 0.77, 0.9):
        count = counts[int(x / 0.25)]
        outside = not lower <= x <= upper
        assert colour_at(x, 0.5 * count) == rgb(plots.OUTSIDE if outside else plots.INSIDE), x
        above = colour_at(x, count + 0.6)
        assert above == (rgb(plots.TAIL) if outside else (255, 255, 255)), x


@pytest.mark.parametrize("shares", [[0.17, 0.06], [0.013, 0.004]])
def test_a_percent_axis_labels_each_tick_with_its_own_value(monkeypatch, shares):
    """The Pareto's bottom axis, 0 .. 17 % (ticks every 2.5 %) and 0 .. 1.3 % (every 0.2 %),
    and its cumulative axis: each drawn label is the value at its tick, as the axis places it
    (a fixed 0 decimals once printed the 2.5 % tick as "2%" and 7.5 % as "8%")."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from tolalloc.htmlreport import plots

    drawn = []
    monkeypatch.setattr(plots, "_image", lambda figure, dpi: drawn.append(figure) or b"")
    plots.pareto(["a", "b"], shares, "Pareto", "variance share", dpi=50)
    FigureCanvasAgg(drawn[0]).draw()
    for ax in drawn[0].axes:
        ticks = [t for t in ax.xaxis.get_major_ticks()
                 if ax.get_xlim()[0] <= t.get_loc() <= ax.get_xlim()[1]]
        assert len(ticks) >= 3
        for tick in ticks:
            label = tick.label1.get_text() or tick.label2.get_text()
            assert label.endswith("%") and float(label[:-1]) == pytest.approx(
                tick.get_loc(), abs=1e-9), (label, tick.get_loc())
    assert plots._percent(-0.0) == "0%" and plots._percent(99.25) == "99.25%"


@pytest.mark.parametrize("enabled", [True, False])
def test_write_pdf_pauses_the_garbage_collector_and_restores_it(tmp_path, monkeypatch,
                                                                enabled):
    """write_pdf pauses Python's cyclic collector while WeasyPrint lays the page out and
    writes it (its boxes and styles made every full collection long), then restores the
    state it found, on or off."""
    import gc

    import weasyprint

    from tolalloc.htmlreport import write_pdf

    seen = []
    render, write = weasyprint.HTML.render, weasyprint.Document.write_pdf

    def watched_render(self, *args, **kwargs):
        seen.append(gc.isenabled())
        return render(self, *args, **kwargs)

    def watched_write(self, *args, **kwargs):
        seen.append(gc.isenabled())
        return write(self, *args, **kwargs)

    monkeypatch.setattr(weasyprint.HTML, "render", watched_render)
    monkeypatch.setattr(weasyprint.Document, "write_pdf", watched_write)
    before = gc.isenabled()
    (gc.enable if enabled else gc.disable)()
    try:
        assert write_pdf("<p>collector</p>", tmp_path / "page.pdf") == 1
        assert gc.isenabled() is enabled
    finally:
        (gc.enable if before else gc.disable)()
    assert seen == [False, False]   # the layout and the writing


def _numbers(text: str) -> list[float]:
    return [float(n) for n in re.findall(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", text)]


def test_figures_are_written_compact_and_draw_the_same(monkeypatch):
    """Issue 20: the SVG of a figure without what only repeats (prolog, metadata, comments,
    naming groups, the same style on every element) and its coordinates rounded to 0.01 pt;
    against matplotlib's own SVG of the same figure, path by path."""
    from tolalloc.htmlreport import plots

    def draw():
        return plots.histogram([0.0, 0.25, 0.5, 0.75, 1.0], [3, 9, 7, 1], 0.1, 0.8, 0.45, 0.2,
                               "mm", "workbook")

    compact = draw()
    monkeypatch.setattr(plots, "_compact", lambda svg: svg)
    raw = draw()
    assert len(compact) < 0.75 * len(raw)
    assert compact.startswith("<svg") and "<metadata" not in compact
    # every coordinate has at most two decimals (a scale() would keep its digits)
    unscaled = re.sub(r"scale\([^)]*\)", "", compact)
    attributes = re.findall(r'="([^"]*)"', unscaled.split("</style>", 1)[1])  # not the text
    assert not any(re.search(r"\d\.\d{3}", value) for value in attributes)
    # the same paths in the same order, each point within half a hundredth of a pt
    raw_paths = re.findall(r'<path (?:id="[^"]*" )?d="([^"]*)"', raw)
    compact_paths = re.findall(r'<path (?:id="[^"]*" )?d="([^"]*)"', compact)
    assert len(raw_paths) == len(compact_paths) > 20
    for before, after in zip(raw_paths, compact_paths):
        assert re.sub(r"[^A-Za-z]", "", before) == re.sub(r"[^A-Za-z]", "", after)
        assert _numbers(after) == pytest.approx(_numbers(before), abs=0.005 + 1e-9)
    # each text where matplotlib placed it (a turn by 0 degrees dropped), every class used
    # defined
    def texts(svg):
        return [(text, float(x), float(y)) for x, y, text in re.findall(
            r'<text [^>]*?x="([^"]*)" y="([^"]*)"[^>]*>([^<]*)<', svg)]

    assert len(texts(compact)) == len(texts(raw)) > 10
    for (text, x, y), (raw_text, raw_x, raw_y) in zip(texts(compact), texts(raw)):
        assert text == raw_text and x == pytest.approx(raw_x, abs=0.005 + 1e-9) and \
            y == pytest.approx(raw_y, abs=0.005 + 1e-9)
    assert "rotate(-0 " in raw and "rotate(-0 " not in compact
    style = compact[compact.index("<style"):compact.index("</style>")]
    for name in set(re.findall(r'class="(s\d+)"', compact)):
        assert f".{name}{{" in style
    assert compact.count("<g") == compact.count("</g>")


def test_file_text_is_data(runs, tmp_path):
    """Text from a file (an ID, a warning, a setting) is escaped, never markup."""
    document = json.loads(json.dumps(runs["linear"]["document"]))
    evil = '<script>alert("x")</script><img src=http://example.com/x>'
    document["contributors"][0]["id"] = evil
    document["monte_carlo"]["variance_share"] = {
        (evil if k == runs["linear"]["document"]["contributors"][0]["id"] else k): v
        for k, v in document["monte_carlo"]["variance_share"].items()}
    document["warnings"] = ["=HYPERLINK(\"http://example.com\") & <b>bold</b>"]
    html = render_html(document, now=NOW)
    assert "<script>" not in html and "<img src=http" not in html
    assert "&lt;script&gt;" in html and "&lt;b&gt;bold&lt;/b&gt;" in html


def _strip(document: dict, *paths: str) -> dict:
    document = json.loads(json.dumps(document))
    for path in paths:
        *parents, last = path.split(".")
        target = document
        for part in parents:
            target = target[int(part)] if isinstance(target, list) else target.get(part, {})
        if isinstance(target, dict):
            target.pop(last, None)
    return document


@pytest.mark.parametrize("missing", [
    ("monte_carlo",), ("verdict",), ("allocation",), ("profile", "stagger_design"),
    ("monte_carlo.histogram", "monte_carlo.variance_share", "monte_carlo.stages"),
    ("allocation.achieved", "allocation.rows"), ("modified_rss", "statistical"),
    ("worst_case.stages", "nominal.stage1"), ("tool", "seed", "input", "output"),
])
def test_missing_keys_are_skipped_not_fatal(runs, missing):
    document = _strip(runs["rv"]["document"], *missing)
    html = render_html(document, now=NOW)
    assert "Traceability" in html
    spans = number_spans(html)
    check_numbers(spans, document)
    if "verdict" in missing:
        assert 'data-verdict="unknown"' in html and "NO VERDICT" in html


def test_keys_other_helpers_add_are_rendered(runs):
    """at_mean_inputs, allocation margins and measured rows appear when present."""
    document = json.loads(json.dumps(runs["rv"]["document"]))
    document["at_mean_inputs"] = dict(document["mean"])
    document["mean"] = {k: v + 0.01 for k, v in document["mean"].items()}
    for row in document["allocation"]["rows"]:
        row["margin"] = 0.25
    document["cpk_target"] = 1.33
    document["measured"] = [
        {"id": "pin_radius_error", "supplier": "Supplier A", "n": 32, "mean": -0.001,
         "std": 0.0002, "cp": 1.6, "cpk": 1.4, "cpk_ci95": [1.1, 1.7],
         "distribution": "normal"},
        {"id": "cycloid_runout", "supplier": "Supplier B", "n": 45, "mean": 0.0, "std": 0.0003,
         "cp": 2.0, "cpk": 1.9, "cpk_ci95": [1.5, 2.3], "distribution": "normal"}]
    html = render_html(document, now=NOW)
    check_numbers(number_spans(html), document)
    assert "Output at the mean inputs" in html and 'data-key="at_mean_inputs.total"' in html
    assert "Margin" in html and 'data-key="allocation.rows.0.margin"' in html
    assert "Measured rows: capability" in html
    # the first row's Cpk lower bound 1.1 is under the target 1.33: shaded; the second is not
    table = html[html.index('class="measured"'):]
    assert table.count('<tr class="limit">') == 1


def test_pareto_names_thirty_rows_and_sums_the_rest(runs):
    document = json.loads(json.dumps(runs["linear"]["document"]))
    base = document["contributors"][0]
    document["contributors"] = [dict(base, id=f"row_{k:02d}", variance_share=1 / 40,
                                     worst_case_share=1 / 40) for k in range(40)]
    document["monte_carlo"].pop("variance_share")
    html = render_html(document, now=NOW)
    table = html[html.index('class="pareto"'):]
    table = table[:table.index("</table>")]
    assert table.count("<tr>") == 30 + 1                  # header + 30 named rows
    assert "others (10 rows)" in table
    others = re.search(r'others \(10 rows\).*?data-value="([^"]+)"', table).group(1)
    assert float(others) == pytest.approx(10 / 40, rel=1e-12)      # the 10 others summed


def test_the_profile_and_stage_parts_only_for_the_rv_model(runs):
    linear = render_html(runs["linear"]["json"], now=NOW)
    assert "Stage breakdown" not in linear and "Cycloid profile" not in linear
    rv = render_html(runs["rv"]["json"], now=NOW)
    assert "Stage breakdown" in rv and "Cycloid profile" in rv


def test_traceability_hashes_the_files_it_has(runs):
    import hashlib

    html = render_html(runs["rv"]["json"], now=NOW)
    digest = hashlib.sha256(runs["rv"]["workbook"].read_bytes()).hexdigest()
    assert digest in html
    assert hashlib.sha256(runs["rv"]["json"].read_bytes()).hexdigest() in html
    assert "tolalloc 0.1.0" in html or "tolalloc " in html
    assert "2026-01-02 03:04" in html
    section = html[html.index('id="traceability"'):]
    assert ">Seed</dt><dd>11<" in section and "20,000" in section
    # the workbook says seed 121; this run used --seed 11, and the page says so
    assert "the run used 11" in section


def test_an_input_hash_recorded_by_the_run_wins_and_a_change_is_said(runs, tmp_path):
    import hashlib

    document = dict(runs["linear"]["document"], input=str(SAMPLES / "motor-assembly-gap.xlsx"))
    now = hashlib.sha256((SAMPLES / "motor-assembly-gap.xlsx").read_bytes()).hexdigest()
    assert document["input_sha256"] == now  # the run records the hash of what it read
    html = render_html(document, now=NOW)
    assert now in html and "it changed after the run" not in html
    document.pop("input_sha256")
    html = render_html(document, now=NOW)
    assert now in html and "when the report was made (the run records no hash)" in html
    html = render_html(dict(document, input_sha256="0" * 64), now=NOW)
    assert "0" * 64 in html and f"now has SHA-256 {now}: it changed after the run" in html


def test_batch_report_compares_then_one_section_per_supplier(batch):
    html = render_html(batch["result"], now=NOW)
    document = batch["result"].to_dict()
    for item, entry in zip(document["files"], batch["result"].entries):
        item["document"] = entry.document
    check_numbers(number_spans(html), document)
    comparison = html[html.index('id="comparison"'):html.index('<section class="file"')]
    names = re.findall(r'<tr[^>]*data-file="([^"]+)"', comparison)
    yields = {Path(f["path"]).name: f["yield"] for f in document["files"]}
    assert sorted(names, key=lambda n: yields[n]) == names          # lowest yield first
    assert len(names) == 3
    for entry in batch["result"].entries:   # each file's verdict, in the comparison too
        status = entry.document["verdict"]["status"]
        assert f'status-{status}' in comparison
    assert html.count('<section class="file"') == 3
    assert html.count('data-figure="histogram"') == 3


def test_batch_report_from_the_batch_json_and_summary_workbook(batch):
    for source in (batch["json"], batch["summary"]):
        loaded = readback.load(source)
        html = render_html(source, now=NOW)
        check_numbers(number_spans(html), loaded.document)
        assert html.count('<section class="file"') == 3
        assert "carries no verdicts" not in html              # today's batch document has none


def test_write_report_writes_html_and_pdf_paths(runs, tmp_path):
    pytest.importorskip("weasyprint", reason="WeasyPrint is not installed")
    files = write_report(runs["linear"]["json"], tmp_path / "r.html", tmp_path / "r.pdf",
                         now=NOW, paper="Letter")
    assert files.html.read_text(encoding="utf-8").count("size: letter") == 1
    assert files.pdf.read_bytes().startswith(b"%PDF") and files.pages >= 2
    with pytest.raises(OutputError, match="does not exist"):
        write_report(runs["linear"]["json"], tmp_path / "no" / "r.html")
    # ours is replaced; someone else's file only with overwrite (--force); never the source
    write_report(runs["linear"]["json"], tmp_path / "r.html", now=NOW)
    (tmp_path / "notes.html").write_text("<p>my notes</p>", encoding="utf-8")
    with pytest.raises(OutputError, match="is not an output tolalloc wrote"):
        write_report(runs["linear"]["json"], tmp_path / "notes.html")
    assert (tmp_path / "notes.html").read_text(encoding="utf-8") == "<p>my notes</p>"
    write_report(runs["linear"]["json"], tmp_path / "notes.html", overwrite=True)
    with pytest.raises(OutputError, match="is the source"):
        write_report(runs["linear"]["json"], runs["linear"]["json"], overwrite=True)
    write_report(runs["linear"]["json"], None, files.pdf, now=NOW)      # our PDF: replaced
    (tmp_path / "other.pdf").write_bytes(b"%PDF-1.4\n% someone else's\n")
    with pytest.raises(OutputError, match="is not an output tolalloc wrote"):
        write_report(runs["linear"]["json"], None, tmp_path / "other.pdf")
    with pytest.raises(OutputError, match="Paper"):
        write_report(runs["linear"]["json"], tmp_path / "r.html", paper="A5")


# ---------------------------------------------------------------------------------------------
# as a person sees it: Chromium and the PDF
# ---------------------------------------------------------------------------------------------

def _require(available: bool, what: str) -> None:
    if available:
        return
    if IN_CI:
        pytest.fail(f"CI is set but {what}; .ci/run must install it")
    pytest.skip(f"{what} (the browser / PDF checks run in CI)")


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    _require(Path(CHROMIUM).exists(), f"Chromium is not installed at {CHROMIUM}")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _require(False, "the Python package playwright is not installed")
    profile = tmp_path_factory.mktemp("chromium-profile")
    with sync_playwright() as driver:
        context = driver.chromium.launch_persistent_context(
            str(profile), executable_path=CHROMIUM, headless=True,
            args=["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run"])
        yield context
        context.close()


def open_page(browser, path: Path, width: int, screenshot: Path):
    """Load ``path``; return the page, every request it made, and the screenshot path."""
    page = browser.new_page()
    page.set_viewport_size({"width": width, "height": 900})
    requests = []
    page.on("request", lambda request: requests.append(request.url))
    page.goto(path.as_uri(), wait_until="load")
    page.screenshot(path=str(screenshot), full_page=True)
    return page, requests


def assert_not_blank(png: Path, minimum_ink: float = 0.02) -> None:
    from PIL import Image

    image = Image.open(png).convert("L")
    histogram = image.histogram()
    dark = sum(histogram[:200]) / (image.width * image.height)
    assert dark > minimum_ink, f"{png.name}: only {dark:.3%} of the pixels are ink"
    assert len(image.getcolors(1 << 16) or range(1 << 16)) > 20


def check_page(page, requests, path: Path, document: dict, width: int) -> None:
    # nothing but the page itself and its inline images was requested
    outside = [u for u in requests if u != path.as_uri() and not u.startswith("data:")]
    assert outside == [], outside
    images = page.evaluate("""() => Array.from(document.images).map(i => ({
        ok: i.complete && i.naturalWidth > 0, width: i.getBoundingClientRect().width,
        alt: i.alt}))""")
    assert images and all(i["ok"] for i in images), images
    assert all(i["width"] > 0.5 * min(width, 800) - 40 for i in images), images
    spans = page.evaluate("""() => Array.from(document.querySelectorAll('[data-key]')).map(
        e => ({text: e.textContent, attributes: Object.fromEntries(
            Array.from(e.attributes).filter(a => a.name.startsWith('data-'))
                 .map(a => [a.name, a.value]))}))""")
    assert check_numbers(spans, document) > 30
    # the page fits the screen: wide tables scroll inside their box, not the whole page
    overflow = page.evaluate("() => document.documentElement.scrollWidth - window.innerWidth")
    assert overflow <= 1, f"the page is {overflow}px wider than a {width}px screen"
    assert page.evaluate("() => document.styleSheets.length") >= 1


@pytest.mark.parametrize("width", [1200, 390])   # a desktop and a phone
@pytest.mark.parametrize("name", ["rv", "linear"])
def test_chromium_renders_the_run_report(browser, runs, tmp_path, name, width):
    path = tmp_path / f"{name}.html"
    write_report(runs[name]["json"], path, now=NOW)
    page, requests = open_page(browser, path, width, tmp_path / f"{name}-{width}.png")
    try:
        check_page(page, requests, path, runs[name]["document"], width)
        labels = {"pass": "PASS", "at-risk": "AT RISK", "fail": "FAIL"}
        verdict = runs[name]["document"]["verdict"]["status"]
        # the design as submitted leads; the allocated bands' verdict sits inside its block
        assert page.locator(f'[data-verdict="{verdict}"] > div > .badge').inner_text().strip() \
            == labels[verdict]
        allocated = (runs[name]["document"].get("allocated_verdict") or {}).get("status")
        if allocated:
            assert page.locator(f'[data-allocated-verdict="{allocated}"] .badge').inner_text() \
                .strip() == labels[allocated]
        colour = page.evaluate("""() => getComputedStyle(
            document.querySelector('.verdict .badge')).backgroundColor""")
        assert colour == {"pass": "rgb(30, 122, 60)", "at-risk": "rgb(154, 91, 0)",
                          "fail": "rgb(179, 38, 30)"}[verdict]
    finally:
        page.close()
    assert_not_blank(tmp_path / f"{name}-{width}.png")


def test_chromium_shows_every_section_of_the_design_review(browser, runs, tmp_path):
    """Issue 20: the title block, the design as submitted, the inputs, the proposal, the
    what-if and the assumptions are on the rendered page, with the document's numbers."""
    path = tmp_path / "review.html"
    write_report(runs["rv"]["json"], path, now=NOW)
    document = runs["rv"]["document"]
    page, requests = open_page(browser, path, 1200, tmp_path / "review.png")
    try:
        for selector in ("[data-title-block]", "[data-as-submitted]", "table.contributors",
                         "table.allocation", "table.what-if", "table.halved",
                         "section.assumptions"):
            assert page.locator(selector).first.is_visible(), selector
        rows = page.locator("table.contributors tbody tr")
        assert rows.count() == len(document["contributors"])
        shown = page.evaluate("""() => Array.from(document.querySelectorAll(
            'table.what-if [data-key]')).map(e => [e.dataset.key, Number(e.dataset.value)])""")
        expected = {f"what_if.scale.{k}.yield": p["yield"]
                    for k, p in enumerate(document["what_if"]["scale"])}
        assert {k: v for k, v in shown if k in expected} == expected
    finally:
        page.close()


def test_chromium_renders_the_workbook_and_batch_reports(browser, runs, batch, tmp_path):
    for label, source in (("workbook", runs["rv"]["workbook"]), ("batch", batch["result"])):
        path = tmp_path / f"{label}.html"
        write_report(source, path, now=NOW)
        document = readback.load(source).document
        page, requests = open_page(browser, path, 1000, tmp_path / f"{label}.png")
        try:
            check_page(page, requests, path, document, 1000)
        finally:
            page.close()
        assert_not_blank(tmp_path / f"{label}.png")


def assert_margin_clear(png: Path, margin_mm: float = 13.0, page_mm: float = 210.0) -> None:
    """Nothing is drawn in the right margin of an A4 page (report.css: 13 mm) above the
    footer: a table or figure wider than the page would show there."""
    from PIL import Image

    image = Image.open(png).convert("L")
    per_mm = image.width / page_mm
    strip = image.crop((int(image.width - (margin_mm - 2) * per_mm), 0, image.width,
                        int(image.height - 16 * per_mm)))
    dark = sum(strip.histogram()[:200])
    assert dark == 0, f"{png.name}: {dark} dark pixels in the right margin"


@pytest.fixture(scope="module")
def pdf_tools():
    try:
        import weasyprint  # noqa: F401
    except (ImportError, OSError):
        _require(False, "WeasyPrint (with its Pango libraries) is not installed")
    _require(shutil.which("pdftoppm") is not None and shutil.which("pdftotext") is not None,
             "poppler-utils (pdftoppm, pdftotext) is not installed")


def test_pdf_pages_and_first_page_text(pdf_tools, runs, tmp_path):
    document = runs["rv"]["document"]
    files = write_report(runs["rv"]["json"], None, tmp_path / "rv.pdf", now=NOW)
    subprocess.run(["pdftoppm", "-r", "50", "-png", str(files.pdf), str(tmp_path / "page")],
                   check=True)
    pages = sorted(tmp_path.glob("page-*.png"))
    # issue 20: the RV sample took 8 A4 pages before the report was made compact, then 5
    # before the print styles were made denser (IDs on one line, two traceability pairs a
    # line), then 4 before the what-if sat beside the Pareto and a file's hash on its line
    assert len(pages) == files.pages and files.pages == 3
    for png in pages:
        assert_not_blank(png, 0.005)
        assert_margin_clear(png)
    first = subprocess.run(["pdftotext", "-f", "1", "-l", "1", "-layout", str(files.pdf), "-"],
                           check=True, capture_output=True, text=True).stdout
    assert "Tolerance stack report: RV-40E-121.xlsx" in first
    assert {"pass": "PASS", "at-risk": "AT RISK", "fail": "FAIL"}[
        document["verdict"]["status"]] in first
    assert formatting.share(document["monte_carlo"]["yield"]) in first
    assert formatting.fixed(document["worst_case"]["min"]) in first
    assert f"page 1 of {files.pages}" in first
    fonts = subprocess.run(["pdffonts", str(files.pdf)], capture_output=True, text=True).stdout
    assert "DejaVu-Sans" in fonts and "Serif" not in fonts


def test_the_pdf_draws_its_figures_as_png_and_the_html_as_svg(pdf_tools, runs, tmp_path):
    """Issue 20: the PDF is made from the page with its figures as PNG at PDF_DPI (drawing
    the SVGs took WeasyPrint about 1 s of the RV sample's CPU); the HTML file keeps them as
    SVG, and both state the same time."""
    from tolalloc.htmlreport.render import PDF_DPI

    files = write_report(runs["rv"]["json"], tmp_path / "rv.html", tmp_path / "rv.pdf")
    html = files.html.read_text(encoding="utf-8")
    assert html.count('src="data:image/svg+xml;base64,') == 4 and "image/png" not in html
    listing = subprocess.run(["pdfimages", "-list", str(files.pdf)], check=True,
                             capture_output=True, text=True).stdout
    images = [line.split() for line in listing.splitlines()[2:] if line.split()[2] == "image"]
    # histogram, stages, Pareto and profile, each made 4.8 in wide (plots._figure): 960
    # pixels at 200 dpi, printed about 3.5 in wide (half the A4 text width): above 250 ppi
    assert len(images) == 4 and PDF_DPI == 200
    assert {int(row[3]) for row in images} == {960}
    assert all(int(row[12]) > 250 for row in images)
    made = re.search(r"Report made (\d{4}-\d\d-\d\d \d\d:\d\d)", html).group(1)
    text = subprocess.run(["pdftotext", str(files.pdf), "-"], check=True, capture_output=True,
                          text=True).stdout
    assert f"Report made {made}" in " ".join(text.split())


def test_the_pdf_page_drops_only_the_markup_a_browser_uses(pdf_tools, runs, tmp_path,
                                                          monkeypatch):
    """The page the PDF is made from has no <wbr> (the zero-width space WeasyPrint draws for
    one) and no data-* attributes: fewer boxes for WeasyPrint, the same layout. Checked by
    rendering the RV sample's page with and without that markup: the same pages, each line
    of text with the same words within 1 pt of the same place (WeasyPrint 64 writes the
    zero-width spaces into the PDF's text, 70 does not)."""
    import weasyprint

    from tolalloc.htmlreport import render

    def lines(page: str) -> list[tuple]:
        found = []

        def walk(box, number):
            if type(box).__name__ == "LineBox":
                words = "".join(getattr(child, "text", "") or "" for child in box.descendants())
                found.append((number, round(box.position_x, 1), round(box.position_y, 1),
                              words.replace("\u200b", "").split()))
                return
            for child in getattr(box, "children", []):
                walk(child, number)

        for number, pdf_page in enumerate(weasyprint.HTML(string=page).render().pages):
            walk(pdf_page._page_box, number)
        return found

    lighter = render_html(runs["rv"]["json"], now=NOW, raster=True)
    monkeypatch.setattr(render, "_print_markup", lambda page: page)
    browser = render_html(runs["rv"]["json"], now=NOW, raster=True)
    assert browser.count("<wbr>") > 100 and browser.count("data-key=") > 300
    assert "<wbr>" not in lighter and "data-key=" not in lighter and "data-value" not in lighter
    assert lighter.count('<span class="num') == browser.count('<span class="num')
    found, expected = lines(lighter), lines(browser)
    assert len(found) > 300 and len(found) == len(expected)
    for (page, x, y, words), (page_, x_, y_, words_) in zip(found, expected):
        # WeasyPrint 64 sizes a column with the spaces up to 0.5 pt apart from the <wbr>s
        assert (page, words) == (page_, words_) and abs(x - x_) <= 1 and abs(y - y_) <= 1
    monkeypatch.undo()
    # text from a file is escaped (its quotes and brackets entities): never the report's markup
    assert render._print_markup(
        '<span class="num" data-key="a.b" data-value="-1.2e-05">-1.2e-05</span> a<wbr>b '
        'data-key=&#34;x&#34; &lt;wbr&gt;') == (
        '<span class="num">-1.2e-05</span> a\u200bb data-key=&#34;x&#34; &lt;wbr&gt;')


def test_the_compiled_templates_are_cached_as_python_caches_bytecode(tmp_path, monkeypatch):
    """The templates' compiled code is kept where Python keeps the package's bytecode (here
    PYTHONPYCACHEPREFIX, a temporary folder), named by what made it: a new process's
    environment compiles nothing; one of another fingerprint (another Jinja, another
    render.py) compiles anew; a damaged entry is compiled anew, with the same output; nothing
    is written under PYTHONDONTWRITEBYTECODE."""
    import hashlib
    import sys

    import jinja2
    from jinja2 import compiler, runtime

    from tolalloc.htmlreport import formatting as report_formatting, render

    code = hashlib.sha256(b"".join(Path(m).read_bytes() for m in (
        compiler.__file__, runtime.__file__, render.__file__, report_formatting.__file__)))
    fingerprint = f"{sys.implementation.cache_tag}.{code.hexdigest()[:16]}"
    assert render._compiled_fingerprint() == fingerprint
    monkeypatch.setattr(sys, "pycache_prefix", str(tmp_path / "cache"))
    monkeypatch.setattr(sys, "dont_write_bytecode", False)
    fresh = render._environment.__wrapped__   # a new process's environment (no lru_cache)
    info = {"origin": "o", "files": [], "version": "1", "report_version": "1", "seed": None,
            "samples": None, "written": None, "now": "n", "run_settings": [], "settings": [],
            "unset": [], "notes": []}
    page = str(fresh().get_template("_trace.j2").module.trace(info, 2))
    entries = sorted((tmp_path / "cache").rglob("templates-*"))
    assert len(entries) == 2   # _trace.j2 and the _macros.j2 it imports
    assert all(entry.name.endswith("." + fingerprint) for entry in entries)
    compiled = []
    compile_ = jinja2.Environment.compile
    monkeypatch.setattr(jinja2.Environment, "compile",
                        lambda self, *a, **k: compiled.append(a) or compile_(self, *a, **k))
    fresh().get_template("_trace.j2").module   # the module imports _macros.j2
    assert compiled == []
    monkeypatch.setattr(render, "_compiled_fingerprint", lambda: "other")
    fresh().get_template("_trace.j2").module
    assert len(compiled) == 2
    monkeypatch.setattr(render, "_compiled_fingerprint", lambda: fingerprint)
    for entry in entries:
        entry.write_bytes(entry.read_bytes()[:40])   # cut short, as a crash could leave it
    again = fresh().get_template("_trace.j2").module.trace
    assert len(compiled) == 4 and str(again(info, 2)) == page
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    monkeypatch.setattr(sys, "pycache_prefix", str(tmp_path / "none"))
    fresh().get_template("_trace.j2").module
    assert not (tmp_path / "none").exists()


def test_pdf_of_a_batch_starts_with_the_comparison(pdf_tools, batch, tmp_path):
    files = write_report(batch["result"], None, tmp_path / "batch.pdf", now=NOW)
    first = subprocess.run(["pdftotext", "-f", "1", "-l", "1", str(files.pdf), "-"],
                           check=True, capture_output=True, text=True).stdout
    assert "Supplier yield report: 3 workbooks" in first and "Supplier comparison" in first
    # one section per supplier, each starting on its own page
    assert files.pages >= 4
    # issue 20: the batch's figures are PNG at PDF_DPI as a run's are (WeasyPrint 64 drew the
    # SVGs' text several times too large): the comparison made 7.0 in wide (plots.WIDTH),
    # 1400 pixels at 200 dpi; each input's histogram and Pareto 4.8 in (plots._figure), 960
    listing = subprocess.run(["pdfimages", "-list", str(files.pdf)], check=True,
                             capture_output=True, text=True).stdout
    images = [line.split() for line in listing.splitlines()[2:] if line.split()[2] == "image"]
    assert [int(row[3]) for row in images] == [1400] + [960] * 6
    # each printed at about 200 dots per inch or finer (the comparison over the 7.1 in text
    # width, 197)
    assert all(int(row[12]) > 190 for row in images)


# ---------------------------------------------------------------------------------------------
# the command line (tolalloc report, run --report, batch --report)
# ---------------------------------------------------------------------------------------------

def test_cli_report_run_and_batch(runs, tmp_path, capsys):
    html = tmp_path / "r.html"
    assert main(["report", str(runs["linear"]["workbook"]), "-o", str(html)]) == 0
    assert "Tolerance stack report: motor-assembly-gap.xlsx" in html.read_text(encoding="utf-8")
    assert main(["report", str(tmp_path / "missing.json"), "-o", str(html)]) == 2
    assert main(["report", str(runs["linear"]["json"])]) == 2          # no output named
    out = tmp_path / "run.html"
    code = main(["run", str(SAMPLES / "motor-assembly-gap.xlsx"), "--no-output", "--samples",
                 "2000", "--seed", "5", "--report", str(out)])
    assert code == 0 and out.exists() and f"wrote {out}" in capsys.readouterr().out
    files = sorted((SAMPLES / "suppliers").glob("*.xlsx"))
    out = tmp_path / "batch.html"
    assert main(["batch", *map(str, files), "-o", str(tmp_path / "s.xlsx"), "--samples", "2000",
                 "--report", str(out)]) == 0
    assert out.read_text(encoding="utf-8").count('<section class="file"') == 3


def test_the_stack_numbers_mark_each_derived_value_in_its_own_cell(runs):
    """The caption says 'Values marked ∗ the report derives from the allocated bands' mean and
    sigma'; the mark sits in the value's cell (the How column that held it is hidden in print
    and on narrow screens): the allocated Cp and Cpk, and no value the document gives."""
    html = render_html(runs["rv"]["document"], now=NOW, raster=True)
    table = html[html.index('<table class="headline">'):]
    table = table[:table.index("</table>")]
    assert "Values marked &lowast; the report derives from the" in html
    marked = re.findall(r"<tr><td>([^<]+)</td>(.*?)</tr>", table, re.DOTALL)
    rows = {label: cells.count("&lowast;") for label, cells in marked}
    assert rows["Cp"] == rows["Cpk"] == 1 and sum(rows.values()) == 2, rows
    assert re.search(r'<td class="n derived">[^&]*?1\.\d+</span>&#8239;&lowast;</td>', table)


def test_a_verdict_without_a_simulated_failure_gives_its_interval_not_100_percent(runs):
    """The motor sample passes by its Monte Carlo (its worst case leaves the window) with no
    failure in 20,000 samples: the verdict shows the Clopper-Pearson lower end, 0.025^(1 /
    20000) = 99.9816 % (its closed form at n successes of n), not 'yield 100 %'."""
    document = runs["linear"]["document"]
    assert document["verdict"]["basis"] == "monte-carlo" and document["verdict"]["yield"] == 1
    low = 0.025 ** (1 / 20000)
    assert document["verdict"]["yield_ci95"][0] == pytest.approx(low, rel=1e-9)
    html = render_html(document, now=NOW)
    text = re.sub(r"<[^>]+>", "", html)
    assert "yield 100 %" not in text
    assert f"yield ≥ {100 * low:.4f} % (no failure)" in text.replace("&ge;", "≥")


def test_the_what_if_gain_is_in_points_to_the_yields_decimals(runs):
    """The gain of halving a band is its yield less the yield at 1x, in percentage points (the
    column's header): the RV sample's, from the document's two yields, to 4 decimals and
    without a % sign (it read '+0.2 %', and '0.0 %' for a gain of 0.01 points)."""
    from tolalloc.htmlreport.formatting import points

    document = runs["rv"]["document"]
    what_if = document["what_if"]
    base = next(p["yield"] for p in what_if["scale"] if p["factor"] == 1.0)
    html = render_html(document, now=NOW)
    table = html[html.index("<th>Band halved</th>"):]
    table = table[:table.index("</table>")]
    for row in what_if["halved"]:
        gain = 100 * (row["yield"] - base)
        shown = points(row["yield"] - base)
        assert float(shown) == pytest.approx(gain, abs=5e-5) and "%" not in shown
        assert shown.replace("-", "\u2212") in table or shown in table
    assert points(0.0001) == "+0.0100" and points(0.0) == "0.0000" and points(-2e-7) == "0.0000"


def test_the_what_if_says_its_1x_row_is_a_second_estimate_of_the_verdict(runs):
    """The what-if's points are Monte Carlos of their own (10,000 samples), so its 1x yield
    (the RV sample's) differs from the verdict's 20,000-sample one: the note says so with both
    sample counts."""
    document = runs["rv"]["document"]
    one = next(p for p in document["what_if"]["scale"] if p["factor"] == 1.0)
    assert one["yield"] != document["submitted_monte_carlo"]["yield"]
    text = re.sub(r"<[^>]+>", "", render_html(document, now=NOW))
    assert (f"{document['what_if']['samples']:,} samples per point" in text
            and "The 1× row estimates the verdict's yield (20,000 samples) again."
            in text.replace("&times;", "×"))
