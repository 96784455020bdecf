"""Writing the report: the page rendered from its templates (jinja2), its figures
(:mod:`.plots`), the PDF (WeasyPrint) and the checks on where they go (the package
docstring says what the report holds)."""
from __future__ import annotations

import base64
import functools
import math
import os
import re
import struct
import zlib
from collections import Counter
from dataclasses import dataclass
from datetime import datetime
from importlib import resources
from pathlib import Path

from .. import __version__, capability
from ..errors import OutputError
from ..files import check_target, write_atomic
from ..iotools import read_regular
from ..workers import collector_paused
from . import formatting
from .readback import Loaded, load
from .outputs_view import outputs_view
from .view import batch_view, run_view

__all__ = ["write_report", "render_html", "write_pdf", "check_report_path", "check_report_paths",
           "check_available",
           "ReportFiles", "PAPERS", "PDF_INSTALL", "PLOT_RANGE"]

#: paper sizes for @page (the PDF's and the browser's print size)
PAPERS = {"a4": "A4", "letter": "letter"}


@dataclass(frozen=True)
class ReportFiles:
    """What :func:`write_report` wrote: ``html`` and ``pdf`` paths (None when not asked),
    ``kind`` ('run' or 'batch'), ``pages`` of the PDF (None without one) and the ``notes`` on
    the source (what it could not provide)."""

    html: Path | None
    pdf: Path | None
    kind: str
    pages: int | None = None
    notes: tuple[str, ...] = ()


def check_available(pdf: bool = False) -> None:
    """Raise OutputError naming what the report needs and is missing (jinja2 and matplotlib
    are tolalloc's own dependencies; for ``pdf`` WeasyPrint with its Pango libraries, the
    ``pdf`` extra): called before a long run."""
    missing = []
    for package in ("jinja2", "matplotlib") + (("weasyprint",) if pdf else ()):
        try:
            __import__(package)
        except (ImportError, OSError) as error:  # OSError: WeasyPrint without Pango
            missing.append((package, error))
    if not missing:
        return
    names = "; ".join(f"{package} ({error})" for package, error in missing)
    if any(package != "weasyprint" for package, _ in missing):
        fix = "Reinstall tolalloc with its dependencies: pip install tolalloc"
    else:
        fix = PDF_INSTALL
    raise OutputError(f"The report needs {names}. {fix}.")


#: how to install what the PDF needs (one wording for every message that says it)
PDF_INSTALL = ("Install the pdf extra: pip install 'tolalloc[pdf]' (from a clone: "
               "pip install '.[pdf]'), and on Debian apt-get install libpango-1.0-0 "
               "libpangoft2-1.0-0 fonts-dejavu-core")


def _compiled_fingerprint() -> str:
    """What a template's compiled code depends on besides its source, which Jinja checks
    itself: Python's bytecode (its cache tag) and the code that made it, Jinja's compiler and
    runtime and this module and :mod:`.formatting` (the environment's options, filters and
    finalize, compiled into every template), as a name's suffix. Environments sharing a
    checkout (CI's newest and lowest releases) or an upgraded install never read each other's
    code."""
    import hashlib
    import sys

    from jinja2 import compiler, runtime

    code = hashlib.sha256()
    for module in (compiler.__file__, runtime.__file__, __file__, formatting.__file__):
        code.update(Path(module).read_bytes())
    return f"{sys.implementation.cache_tag}.{code.hexdigest()[:16]}"


def _compiled_templates(jinja2):
    """The templates' compiled code, cached beside the package's own bytecode as Python caches
    a module's (this folder's ``__pycache__``, or under ``PYTHONPYCACHEPREFIX``; nothing is
    written under ``PYTHONDONTWRITEBYTECODE`` or where the folder is not writable), one file a
    template named by :func:`_compiled_fingerprint`; None (no cache) where Python keeps no
    bytecode. Compiling a run page's templates took 0.14 .. 0.19 s of CPU in every process
    (benchmarks/bench_report.py). Jinja checks an entry against the template's source; an
    entry that cannot be read is compiled anew."""
    import importlib.util
    import sys

    if sys.implementation.cache_tag is None:
        return None
    folder = Path(importlib.util.cache_from_source(__file__)).parent
    suffix = _compiled_fingerprint()

    class Cache(jinja2.BytecodeCache):
        def _path(self, bucket) -> Path:
            return folder / f"templates-{bucket.key}.{suffix}"

        def load_bytecode(self, bucket) -> None:
            try:
                bucket.bytecode_from_string(self._path(bucket).read_bytes())
            except Exception:  # missing, unreadable, half written by an older Jinja: compile
                bucket.reset()

        def dump_bytecode(self, bucket) -> None:
            if sys.dont_write_bytecode:
                return
            try:
                folder.mkdir(parents=True, exist_ok=True)
                write_atomic(self._path(bucket), bucket.bytecode_to_string(),
                             follow_link=False)
            except (OSError, OutputError):  # a folder that may not be written: no cache
                pass

    return Cache()


@functools.lru_cache(maxsize=1)
def _environment():
    """The templates' environment, made once: it keeps the compiled templates (a new one per
    render compiled them again each time); nothing in it changes from one render to the next."""
    import jinja2  # check_available() has said what is missing
    loader = jinja2.FunctionLoader(lambda name: _template_text(name))
    # autoescape everywhere: every text from a workbook or JSON is data, never markup
    # finalize: every text shown is cut to formatting.TEXT_CHARACTERS (markup the report
    # builds itself and the figures' data: URIs are not text from a file)
    environment = jinja2.Environment(loader=loader, autoescape=True, trim_blocks=False,
                                     lstrip_blocks=False, undefined=jinja2.StrictUndefined,
                                     keep_trailing_newline=True, finalize=_finalize,
                                     bytecode_cache=_compiled_templates(jinja2))
    environment.filters.update(
        number_attr=_number_attr, svg_data_uri=_figure_uri,
        capfirst=lambda text: (str(text)[:1].upper() + str(text)[1:]) if text else "",
        plain=formatting.plain, share=formatting.share, breakable=_breakable)
    return environment


def _finalize(value):
    from markupsafe import Markup

    if isinstance(value, str) and not isinstance(value, Markup) and \
            not value.startswith(_FIGURE_URIS):
        return formatting.shown(value)
    return value


def _breakable(text) -> str:
    """Escaped text, cut to :data:`formatting.LABEL_CHARACTERS`, with a line-break
    opportunity after each '_', '-', '.' and '/', so a long identifier
    (pin_hole_position_error) wraps at its parts on a phone, not mid-word."""
    from markupsafe import Markup, escape

    text = formatting.shown(text, formatting.LABEL_CHARACTERS)
    return Markup(re.sub(r"([_\-./])", r"\1<wbr>", str(escape(text))))


def _template_text(name: str) -> str:
    return resources.files(__package__).joinpath("templates", name).read_text(encoding="utf-8")


def _number_attr(value) -> str:
    """A data-value attribute: the exact float (repr, as JSON writes it) or the integer."""
    if isinstance(value, bool) or value is None:
        return ""
    if isinstance(value, int):
        return str(value)
    return repr(float(value)) if math.isfinite(value) else ""


#: the figures' data: URIs (:func:`_figure_uri`)
_FIGURE_URIS = ("data:image/svg+xml;base64,", "data:image/png;base64,")


def _figure_uri(image: str | bytes) -> str:
    """A figure's data: URI (the templates' ``svg_data_uri``): SVG text, or the PNG bytes of
    the PDF's figures (:data:`PDF_DPI`)."""
    if isinstance(image, bytes):
        return _FIGURE_URIS[1] + base64.b64encode(image).decode("ascii")
    return _FIGURE_URIS[0] + base64.b64encode(image.encode("utf-8")).decode("ascii")


#: the largest magnitude a figure is drawn from: its spans, sums and squares stay finite (a
#: document read back may hold any finite number; a figure of 1e308 is not drawn)
PLOT_RANGE = 1e150


def _drawable(*groups) -> bool:
    """Whether every number in ``groups`` (numbers, None, or sequences of them) lies within
    +-PLOT_RANGE and any that is not zero above 1 / PLOT_RANGE in magnitude."""
    for group in groups:
        items = group if isinstance(group, (list, tuple)) else [group]
        for value in items:
            if isinstance(value, (list, tuple)):
                if not _drawable(value):
                    return False
            elif value is not None and not (isinstance(value, (int, float)) and (
                    value == 0 or 1 / PLOT_RANGE <= abs(value) <= PLOT_RANGE)):
                return False
    return True


def _run_figures(view: dict, dpi: int | None = None) -> dict:
    """The figures of one run view, SVG text or with ``dpi`` PNG bytes (None where the
    document lacks the data or holds numbers no figure can be drawn from, :func:`_drawable`)."""
    from . import plots

    document = view["document"]
    figures = {"histogram": None, "stages": None, "pareto": None, "profile": None}
    mc = document.get("monte_carlo") or {}
    histogram = mc.get("histogram") or {}
    limits = document.get("limits") or {}
    if histogram.get("edges") and histogram.get("counts") and _drawable(
            histogram["edges"], histogram["counts"], limits.get("lower"), limits.get("upper"),
            mc.get("mean"), mc.get("std")):
        figures["histogram"] = plots.histogram(histogram["edges"], histogram["counts"],
                                               limits.get("lower"), limits.get("upper"),
                                               mc.get("mean"), mc.get("std"), view["unit"],
                                               mc.get("bands"), dpi=dpi)
    stages = view["stages"]
    if stages:
        names, worst, simulated = [], [], []
        for row in stages["rows"]:
            names.append(row["stage"])
            wc = (row["wc_min"].value, row["wc_max"].value)
            worst.append(wc if None not in wc else None)
            mcs = (row["mc_min"].value, row["mc_mean"].value, row["mc_max"].value)
            simulated.append(mcs if None not in mcs else None)
    if stages and _drawable(worst, simulated):
        figures["stages"] = plots.stages(names, worst, simulated, view["unit"],
                                         stages["bands"], dpi=dpi)
    pareto = view["pareto"]
    if pareto and pareto["bar_values"] and _drawable(pareto["bar_values"]):
        figures["pareto"] = plots.pareto(pareto["labels"], pareto["bar_values"],
                                         f"Contributors by {pareto['kind']}",
                                         f"{pareto['kind']}, {pareto['bands']} bands", dpi=dpi)
    profile = document.get("profile") or {}
    curve = profile.get("curve") or {}
    if view["profile"] and view["profile"]["has_curve"] and _drawable(
            curve.get("phi"), curve.get("clearance"), profile.get("phi"), profile.get("target")):
        target_phi = ([math.degrees(p) for p in profile["phi"]]
                      if profile.get("phi") and profile.get("target") else None)
        figures["profile"] = plots.profile([math.degrees(p) for p in curve["phi"]],
                                           curve["clearance"], target_phi,
                                           profile.get("target") if target_phi else None,
                                           dpi=dpi)
    _capability_figures(view, dpi)
    return figures


def _capability_figures(view: dict, dpi: int | None = None) -> None:
    """Each measured row's histogram, normal probability plot and I-MR chart (the row's
    unit), set as ``histogram``, ``probability`` and ``control`` of its capability block
    (None where its numbers cannot be drawn, :func:`_drawable`). The plot's scores and band,
    the chart's limits and a skewed fit's density are tolalloc.capability's."""
    from . import plots

    for block in view["capability"]:
        block["histogram"] = block["probability"] = block["control"] = None
        scale = block["scale"]
        values = block["values"]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            continue
        numbers = [block[k].value for k in ("lower", "upper", "mean", "std", "within")]
        target = block["target"].value if block["target"] else None
        if not _drawable(values, numbers, target):
            continue
        lower, upper, mean, std, within = (None if v is None else v / scale for v in numbers)
        if mean is None or std is None:
            continue
        shown = [v / scale for v in values]
        fit = block["fit"]
        density = None
        if fit["kind"] in capability.KINDS and fit["kind"] not in ("normal", "empirical") \
                and fit["parameters"]:
            def density(x, fit=fit):
                return capability.fitted_pdf(fit["kind"], fit["parameters"], x * scale) * scale
        block["histogram"] = plots.capability_histogram(
            shown, lower, upper, None if target is None else target / scale, mean, std, within,
            block["unit"], f"{fit['kind']} fit", density, dpi=dpi)
        if len(shown) >= 2 and std > 0:
            plot = capability.probability_plot(shown)
            note = (f"AD A² {block['statistic'].text}\np {block['p_value'].text}"
                    if block["statistic"].present and block["p_value"].present else None)
            block["probability"] = plots.probability_plot(
                plot.values, plot.z, plot.line, plot.band_z, plot.lower, plot.upper,
                plot.confidence, block["unit"], note, dpi=dpi)
            chart = capability.individuals_chart(shown)
            block["control"] = plots.control_chart(
                chart.values, chart.centre, chart.lower, chart.upper, chart.moving_ranges,
                chart.range_centre, chart.range_upper, block["unit"], dpi=dpi)


def _batch_figures(batch: dict, dpi: int | None = None) -> None:
    """The batch comparison's figures, set as ``figure`` and ``measured_figure``: the yield
    per input with its 95 % interval as toleranced, and as measured (None without measured
    parts), lowest first as the comparison ranks them."""
    from . import plots

    target = batch["target"]
    for key, entries, value, interval in (
            ("figure", batch["with_yield"], "yield_value", "interval"),
            ("measured_figure", batch["with_measured"], "m_value", "m_interval_value")):
        batch[key] = plots.batch_yields(
            [e["supplier"] or e["name"] for e in entries], [e[value] for e in entries],
            [tuple(e[interval]) if e[interval] and None not in e[interval] else None
             for e in entries], target, dpi=dpi) if entries else None


def _figure_size(image: str | bytes) -> tuple[float, float]:
    """A figure's width and height: a PNG's pixels (its IHDR chunk, the first after the
    8-byte signature), an SVG's viewBox (pt)."""
    if isinstance(image, bytes):
        return struct.unpack(">II", image[16:24])
    box = re.search(r'viewBox="0 0 ([\d.]+) ([\d.]+)"', image)
    return float(box.group(1)), float(box.group(2))


def _shared_figures(entries: list[dict]) -> list[dict]:
    """The figures the batch page shows more than once (inputs with the same numbers, the
    same design's profile), each to be written once in the page's style sheet: its ``class``,
    ``name`` (the run's figure it is: 'pareto', ...), ``image`` and ``ratio`` of height to
    width (the box it is shown in has its proportions); each place showing it gets
    ``{"shared": class}`` for its figure (the figure macro of _macros.j2)."""
    runs = [e["run"] for e in entries if e["run"] is not None]
    counts = Counter(image for run in runs for image in run["figures"].values() if image)
    names = {image: name for run in runs for name, image in run["figures"].items() if image}
    shared: dict = {}
    for image, count in counts.items():
        if count > 1:
            width, height = _figure_size(image)
            shared[image] = {"class": f"figure-{len(shared) + 1}", "name": names[image],
                             "image": image, "ratio": height / width}
    for run in runs:
        for name, image in run["figures"].items():
            if image in shared:
                run["figures"][name] = {"shared": shared[image]["class"]}
    return list(shared.values())


def _trace(loaded: Loaded, now: datetime, document: dict | None) -> dict:
    origin = {"json": "the JSON document of the run",
              "workbook": "the results workbook, read back from its tables",
              "run": "the run itself"}[loaded.origin]
    if loaded.kind == "batch":
        origin = {"json": "the batch's JSON document",
                  "workbook": "the batch summary workbook, read back from its tables",
                  "run": "the batch run itself"}[loaded.origin]
    document = document or {}
    mc = document.get("monte_carlo") or {}
    allocation = document.get("allocation") or {}
    verdict = document.get("verdict") or {}
    run_settings = []
    for label, value in (("Model", document.get("model")),
                         ("Allocation", " / ".join(str(v) for v in (
                             allocation.get("method"), allocation.get("criterion"),
                             allocation.get("status")) if v)),
                         ("Yield target", formatting.share(verdict.get("yield_target"))
                          if verdict.get("yield_target") is not None else None),
                         ("Yield describes", f"the {mc['bands']} bands" if mc.get("bands")
                          else None)):
        if value:
            run_settings.append((label, value))
    seed = document.get("seed", mc.get("seed"))
    used = {"seed": seed, "samples": mc.get("samples")}
    settings, unset = [], []
    for key, value, unit in loaded.settings:
        run_value = used.get(key.strip().lower())
        note = ""
        if run_value is not None and value not in (None, "") and value != run_value:
            note = f"the run used {run_value} (command line)"
        elif run_value is not None and value in (None, ""):
            note = f"the run used {run_value}"
        if value in (None, "") and not note:  # one line for the keys left blank
            unset.append(key)
        else:
            settings.append((key, value, unit, note))
    return {"origin": origin, "files": loaded.files,
            "version": (loaded.document.get("tool") or {}).get("version"),
            "report_version": __version__,
            "seed": None if seed is None else str(seed),
            "samples": formatting.count(mc["samples"]) if mc.get("samples") else None,
            "written": loaded.written.strftime("%Y-%m-%d %H:%M:%S") if loaded.written else None,
            "now": now.strftime("%Y-%m-%d %H:%M"), "run_settings": run_settings,
            "settings": settings, "unset": unset, "notes": loaded.notes}


#: the resolution of a run report's figures in its PDF: a figure printed half the text width
#: wide (3.5 in on A4, drawn 4.8 in wide) gets about 270 dots per inch
PDF_DPI = 200


def render_html(source, *, now: datetime | None = None, paper: str = "A4",
                title: str | None = None, raster: bool = False) -> str:
    """The report of ``source`` (see :func:`write_report`) as HTML text; with ``raster``, the
    page the PDF is made from: its figures PNG images at :data:`PDF_DPI`, its markup
    :func:`_print_markup`."""
    return _render(load(source), now=now, paper=paper, title=title, raster=raster)


#: the page's markup that only a browser uses (the report builds it; text from a file is
#: escaped, its quotes and brackets entities, and never matches): a number's data-*
#: attributes
_DATA_ATTRIBUTES = re.compile(r' data-(?:key|value|derived|factor)="[^"<>]*"')


def _print_markup(html: str) -> str:
    """The page as WeasyPrint is given it: the same layout with fewer boxes. Each <wbr> is
    the zero-width space WeasyPrint draws for it (its user-agent style sheet: an element and
    its ::before box each); the data-* attributes are for tools reading the HTML
    (:mod:`.view`). The RV sample's page held 191 <wbr> and 368 numbers with their
    attributes; WeasyPrint took about a sixth less time without them
    (benchmarks/bench_report.py). A number keeps its span: its nowrap keeps a line from
    breaking it where its box is narrow (overflow-wrap, report.css)."""
    return _DATA_ATTRIBUTES.sub("", html.replace("<wbr>", "\u200b"))


def _render(loaded: Loaded, *, now: datetime | None, paper: str, title: str | None,
            raster: bool = False) -> str:
    check_available(pdf=False)
    size = PAPERS.get(str(paper).lower())
    if size is None:
        raise OutputError(f"Paper '{paper}' is not known; use A4 or Letter.")
    now = (now or datetime.now()).replace(microsecond=0)
    environment = _environment()
    css = _template_text("report.css")
    dpi = PDF_DPI if raster else None
    if loaded.kind == "run":
        view = run_view(loaded.document)
        view["anchor"] = ""
        outputs = outputs_view(loaded.document)  # None for one output
        for entry in outputs["entries"] if outputs else ():
            entry["run"]["figures"] = _run_figures(entry["run"], dpi)
        view["figures"] = _run_figures(view, dpi) if outputs is None else {}
        name = view["input"] or "run"
        page = environment.get_template("report.html.j2").render(
            v=view, o=outputs, css=css, paper=size,
            title=title or f"Tolerance stack report: {name}",
            trace_info=_trace(loaded, now, loaded.document))
    else:
        batch = batch_view(loaded.document)
        for entry in batch["entries"]:
            if entry["run"] is not None:
                entry["run"]["anchor"] = entry["anchor"] + "-"
                entry["run"]["figures"] = _run_figures(entry["run"], dpi)
        batch["shared"] = _shared_figures(batch["entries"])
        _batch_figures(batch, dpi)
        count = batch["files"]
        page = environment.get_template("batch.html.j2").render(
            b=batch, css=css, paper=size,
            title=title or f"Supplier yield report: {count} workbook{'s' if count != 1 else ''}",
            trace_info=_trace(loaded, now, None))
    return _print_markup(page) if raster else page


def _data_only_fetcher(weasyprint):
    """A URL fetcher for WeasyPrint that serves the page's own ``data:`` images and refuses
    everything else (no network, no local file), for either fetcher API of WeasyPrint."""
    if hasattr(weasyprint, "URLFetcher"):  # WeasyPrint >= 68: a fetcher object
        return weasyprint.URLFetcher(allowed_protocols={"data"})

    def fetch(url: str, *args, **kwargs):  # earlier WeasyPrint: a function
        if not url.startswith("data:"):
            raise ValueError(f"the report fetches nothing from outside the page ({url!r})")
        return weasyprint.default_url_fetcher(url, *args, **kwargs)

    return fetch


def write_pdf(html: str, path: str | os.PathLike) -> int:
    """Render the report page ``html`` to a PDF at ``path`` with WeasyPrint; return its pages.

    Raises
    ------
    OutputError  when WeasyPrint (or its Pango libraries) is not installed
    """
    try:
        import weasyprint
    except (ImportError, OSError) as error:  # OSError: the Pango libraries are missing
        raise OutputError(f"The PDF needs WeasyPrint and its Pango libraries ({error}). "
                          f"{PDF_INSTALL}.") from None
    with collector_paused():  # WeasyPrint's boxes and styles (tolalloc.workers)
        document = weasyprint.HTML(string=html,
                                   url_fetcher=_data_only_fetcher(weasyprint)).render()
        data = document.write_pdf()
    write_atomic(path, data)
    return len(document.pages)


def _written_by_tolalloc(path: Path) -> bool:
    """Whether an existing report file is one of ours: the HTML's generator meta tag, or the
    PDF's Creator 'tolalloc ...' (WeasyPrint copies the generator into the document
    information, which may sit in a compressed object stream)."""
    data = read_regular(path)
    if data.startswith(b"%PDF"):
        names = (b"(tolalloc ", "tolalloc ".encode("utf-16-be"))
        chunks = [data]
        for match in re.finditer(rb"stream\r?\n(.*?)endstream", data, re.DOTALL):
            try:
                chunks.append(zlib.decompress(match.group(1)))
            except zlib.error:
                continue
        return any(name in chunk for chunk in chunks for name in names)
    return b'<meta name="generator" content="tolalloc' in data[:4096]


#: the report's kinds: the suffixes a path of the other kind has, and the options that take it
_REPORT_KINDS = {"html": ((".pdf",), "the HTML report (tolalloc report -o, tolalloc run "
                          "--report)", "--pdf (tolalloc report) or --report-pdf (tolalloc run)"),
                 "pdf": ((".html", ".htm"), "the PDF report (tolalloc report --pdf, tolalloc "
                         "run --report-pdf)", "-o (tolalloc report) or --report (tolalloc run)")}


def check_report_path(target: str | os.PathLike, source=None, overwrite: bool = False,
                      kind: str | None = None) -> Path:
    """Check that a report may be written to ``target``; return it as a Path.

    kind : 'html' or 'pdf', the report written there: a path named as the other kind (an
        HTML report to ``R.pdf``) is refused, never written in the wrong format

    Raises
    ------
    OutputError  if it is the source itself, is named as the other kind of report, or breaks
        a rule of every output (:func:`tolalloc.files.check_target`: a link or an existing
        file tolalloc did not write without ``overwrite``, a folder, a pipe or device, a
        missing folder)
    """
    target = Path(target)
    if kind is not None:
        suffixes, what, other = _REPORT_KINDS[kind]
        if target.suffix.lower() in suffixes:
            raise OutputError(f"'{target}' is given as the path of {what} but is named "
                              f"{target.suffix}: write that file with {other}, or give "
                              f"{what.split(' (')[0]} a .{kind} name.")
    if isinstance(source, (str, os.PathLike)) and Path(source).exists() and target.exists() \
            and os.path.samefile(source, target):
        raise OutputError(f"The report '{target}' is the source it describes; choose another "
                          "name.")
    return check_target(target, overwrite=overwrite, ours=_written_by_tolalloc,
                        what="the report", other="choose another name")


def check_report_paths(html_path, pdf_path, source=None, overwrite: bool = False) -> None:
    """:func:`check_report_path` of the HTML and the PDF path (either may be None), each as
    its kind."""
    for target, kind in ((html_path, "html"), (pdf_path, "pdf")):
        if target is not None:
            check_report_path(target, source, overwrite, kind)


def write_report(source, html_path: str | os.PathLike | None = None,
                 pdf_path: str | os.PathLike | None = None, *, now: datetime | None = None,
                 paper: str = "A4", title: str | None = None,
                 overwrite: bool = False, limits=None) -> ReportFiles:
    """Write the report of ``source`` to ``html_path`` and/or ``pdf_path``.

    source : a run document (dict, :func:`tolalloc.report.to_dict`), a batch document (dict
        with "files"), a :class:`tolalloc.batch.BatchResult`, or the path of a ``.json``
        document, a results or batch summary ``.xlsx`` workbook, or a batch output folder
    now : the time the report states (default: now); paper : 'A4' or 'Letter' (@page size)
    title : the report's heading (default from the input's name)
    overwrite : replace an existing file that tolalloc did not write (``--force``)
    limits : :class:`tolalloc.iotools.ReadLimits` of a workbook source (``--max-part-mb``)

    Raises
    ------
    InputError  when the source cannot be read (the message says what is accepted)
    OutputError  when neither path is given, a path may not be written
        (:func:`check_report_path`), or a package the report needs is missing
    """
    if html_path is None and pdf_path is None:
        raise OutputError("Say where to write the report: an HTML path, a PDF path or both.")
    check_report_paths(html_path, pdf_path, source, overwrite)
    loaded = load(source, limits)
    now = now or datetime.now()  # the HTML and the PDF state the same time
    if html_path is not None:
        write_atomic(html_path, _render(loaded, now=now, paper=paper, title=title).encode(
            "utf-8"))
    pages = write_pdf(_render(loaded, now=now, paper=paper, title=title, raster=True),
                      pdf_path) if pdf_path is not None else None
    return ReportFiles(Path(html_path) if html_path is not None else None,
                       Path(pdf_path) if pdf_path is not None else None, loaded.kind, pages,
                       tuple(loaded.notes))
