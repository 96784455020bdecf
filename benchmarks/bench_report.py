"""The HTML / PDF report: its size against the number of inputs, and the CPU its PDF takes.

  size   batches of N inputs made as benchmarks/bench_batch.py makes them (--mode):
           whole  copies of the three supplier workbooks of samples/suppliers, told apart by
                  a note; the copies of one workbook run with its own seed, so the same
                  numbers and the same figures
           base   the base design of samples/suppliers/base and N copies of its
                  pins-acme.xlsx: each input's seed is derived from its files' hashes, so
                  every input has its own numbers and figures
         -> the batch report's HTML bytes, its figures (shown / written: one shown twice is
         written once) and their bytes, and the bytes per input fitted over the sizes
         measured (least squares)
  cpu    the report of the RV sample (RV-40E-121.xlsx, 20,000 samples, seed 11, its results
         workbook written, as tests/test_htmlreport.py runs it): CPU time
         (time.process_time), min / median / max of --repeat, of its phases
           pipeline   the run itself (tolalloc run ... --json, the results workbook written)
           HTML       the page from the JSON document: matplotlib figures and the template
           PDF HTML   the page the PDF is made from (its figures as PNG, render_html(...,
                      raster=True))
           PDF        the PDF from that page as the report writes it (write_pdf: WeasyPrint
                      with the cyclic garbage collector paused); the report part of
                      `--report-pdf` is PDF HTML + PDF; and write_pdf's two parts, measured
                      alike:
             layout   WeasyPrint parsing the page, its styles and the page layout
             write    WeasyPrint drawing the pages and writing the PDF
         against the floor measured in the same run: WeasyPrint laying out and writing a
         trivial page (one paragraph), and matplotlib drawing one empty figure as PNG; with
         --profile, where the CPU goes (cProfile, the top functions)
  templates  compiling a run page's templates in a new environment, as every process does
         without the cache of compiled templates, and with it (render._compiled_templates)
  process  the whole process `python -m tolalloc report rv.json --pdf R.pdf` (CPU and wall,
         fresh processes as benchmarks/bench_startup.py runs them, bytecode cached), in turn
         with its floor: a process importing only the libraries the PDF is made with
         (numpy, jinja2, matplotlib's figure and Agg canvas, Pillow, WeasyPrint); with
         --instructions, also the instructions both execute, counted by valgrind's
         callgrind (repeatable where the CPU times are not; Debian's valgrind)

Run: python benchmarks/bench_report.py [--inputs 4 13 26] [--mode whole] [--samples 20000]
     [--repeat 5] [--profile] [--skip-size] [--skip-cpu] [--instructions]
     (cpu includes process)
"""
from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import json
import os
import platform
import pstats
import re
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from bench_batch import DESIGN, make_inputs  # noqa: E402
from bench_startup import child_environment, measure  # noqa: E402
from tolalloc import __version__  # noqa: E402
from tolalloc.batch import run_batch, write_summary_files  # noqa: E402
from tolalloc.cli import main as cli_main  # noqa: E402
from tolalloc.htmlreport import render_html, write_pdf  # noqa: E402
from tolalloc.pipeline import RunOptions  # noqa: E402
from tolalloc.workers import collector_paused  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
NOW = datetime(2026, 1, 2, 3, 4)
#: a figure: an <img>'s source, or a figure shown more than once, in the style sheet
_IMAGE = re.compile(r'data:image/svg\+xml;base64,[A-Za-z0-9+/=]+')
_PLACES = re.compile(r'<figure class="keep" data-figure=')


def batch_size(mode: str, count: int, samples: int, folder: Path) -> dict:
    paths = make_inputs(mode, count, folder / "in")
    out = folder / "out"
    result = run_batch([str(p) for p in paths], RunOptions(samples=samples), output=out,
                       base=DESIGN if mode == "base" else None)
    write_summary_files(result, out)
    html = render_html(out, now=NOW)
    images = _IMAGE.findall(html)
    return {"inputs": count, "bytes": len(html.encode("utf-8")),
            "figures": len(_PLACES.findall(html)), "distinct": len(set(images)),
            "figure_bytes": sum(map(len, images))}


def rv_document(folder: Path) -> Path:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        cli_main(["run", str(ROOT / "samples" / "RV-40E-121.xlsx"), "-o",
                  str(folder / "rv.results.xlsx"), "--json", "--samples", "20000", "--seed",
                  "11"])
    path = folder / "rv.json"
    path.write_text(json.dumps(json.loads(out.getvalue())), encoding="utf-8")
    return path


def rv_cpu(source: Path, folder: Path) -> tuple[dict, int]:
    """CPU time [s] of each phase of the RV sample's report, and the PDF's pages."""
    import weasyprint

    times = {}
    start = time.process_time()
    render_html(source, now=NOW)
    times["html"] = time.process_time() - start
    start = time.process_time()
    html = render_html(source, now=NOW, raster=True)
    times["pdf_html"] = time.process_time() - start
    start = time.process_time()
    pages = write_pdf(html, folder / "rv.pdf")
    times["pdf"] = time.process_time() - start
    with collector_paused():  # as write_pdf runs WeasyPrint
        start = time.process_time()
        document = weasyprint.HTML(string=html).render()
        times["layout"] = time.process_time() - start
        start = time.process_time()
        document.write_pdf()
        times["write"] = time.process_time() - start
    return times, pages


def floor_cpu() -> dict:
    """CPU time [s] of the floor: WeasyPrint on a trivial page, matplotlib on an empty
    figure (the least either does for one page or one figure)."""
    import matplotlib
    import weasyprint
    from matplotlib.figure import Figure

    matplotlib.use("Agg")
    start = time.process_time()
    weasyprint.HTML(string="<p>floor</p>").render().write_pdf()
    middle = time.process_time()
    Figure(figsize=(4.8, 2.7)).savefig(io.BytesIO(), format="png", dpi=200)
    return {"weasyprint": middle - start, "figure": time.process_time() - middle}


#: the templates of a run's page (what `tolalloc report RUN.json` compiles)
TEMPLATES = ("report.html.j2", "_run.j2", "_macros.j2", "_trace.j2", "_rare.j2", "_outputs.j2",
             "_capability.j2")


def template_cpu(folder: Path) -> dict[str, float]:
    """CPU time [s] of getting every template in a new environment (a new process's), compiled
    and from the cache of compiled templates (kept in ``folder`` as PYTHONPYCACHEPREFIX)."""
    from tolalloc.htmlreport import render

    times = {}
    before = sys.pycache_prefix, sys.dont_write_bytecode
    sys.pycache_prefix, sys.dont_write_bytecode = str(folder / "templates"), False
    try:
        for kind in ("compiled", "cached"):   # the first fills the cache the second reads
            environment = render._environment.__wrapped__()
            start = time.process_time()
            for name in TEMPLATES:
                environment.get_template(name)
            times[kind] = time.process_time() - start
    finally:
        sys.pycache_prefix, sys.dont_write_bytecode = before
    return times


#: the floor of the whole process: the libraries the PDF is made with, imported
PROCESS_FLOOR = ("import numpy, jinja2, matplotlib.figure, matplotlib.backends.backend_agg, "
                 "PIL.Image, weasyprint")


def report_command(source: Path, pdf: Path) -> list[str]:
    """The whole process measured: `tolalloc report SOURCE --pdf PDF`."""
    return [sys.executable, "-m", "tolalloc", "report", str(source), "--pdf", str(pdf), "--force"]


def process_cpu(source: Path, folder: Path, repeat: int) -> dict[str, list[float]]:
    """Wall and CPU time [s] of the whole `tolalloc report SOURCE --pdf` process and of its
    floor (:data:`PROCESS_FLOOR`), run in turn after a warm-up of each."""
    environment = child_environment(str(folder / "pycache"))
    return measure(report_command(source, folder / "process.pdf"),
                   [sys.executable, "-c", PROCESS_FLOOR], repeat, environment)


def process_instructions(source: Path, folder: Path) -> dict[str, int]:
    """Instructions executed by the whole `tolalloc report SOURCE --pdf` process and by its
    floor (:data:`PROCESS_FLOOR`), each counted once by valgrind's callgrind: the same count
    for the same code, inputs and environment whatever else the machine runs (its timings
    here wander by up to 1.8x within minutes). One BLAS thread and a fixed hash seed keep
    the counts repeatable; the bytecode and the templates are cached by a run before."""
    environment = child_environment(str(folder / "pycache"))
    environment.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", PYTHONHASHSEED="0")
    tool = report_command(source, folder / "counted.pdf")
    subprocess.run(tool, cwd=ROOT, env=environment, check=True, capture_output=True)
    counts = {}
    for name, command in (("tool", tool), ("floor", [sys.executable, "-c", PROCESS_FLOOR])):
        done = subprocess.run(["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null",
                               *command], cwd=ROOT, env=environment, check=True,
                              capture_output=True, text=True)
        counts[name] = int(re.search(r"Collected : (\d+)", done.stderr).group(1))
    return counts


def spread(values: list[float]) -> str:
    return (f"min {min(values):.2f} s, median {statistics.median(values):.2f} s, "
            f"max {max(values):.2f} s")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--inputs", type=int, nargs="+", default=[4, 13, 26])
    parser.add_argument("--mode", choices=("whole", "base"), default="whole")
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--profile", action="store_true")
    parser.add_argument("--skip-size", action="store_true")
    parser.add_argument("--skip-cpu", action="store_true")
    parser.add_argument("--instructions", action="store_true",
                        help="also count the whole process's instructions with valgrind")
    args = parser.parse_args(argv)
    import matplotlib
    import weasyprint

    print(f"tolalloc {__version__}, Python {platform.python_version()}, matplotlib "
          f"{matplotlib.__version__}, WeasyPrint {weasyprint.__version__}, "
          f"{platform.machine()} {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if not args.skip_size:
            rows = []
            for count in args.inputs:
                row = batch_size(args.mode, count, args.samples, tmp / f"batch-{count}")
                rows.append(row)
                print(f"batch of {count:3d} inputs ({args.mode}): HTML "
                      f"{row['bytes'] / 1e6:.3f} MB, {row['figures']} figures shown, {row['distinct']} written, in "
                      f"{row['figure_bytes'] / 1e6:.3f} MB")
            if len(rows) > 1:
                xs = [r["inputs"] for r in rows]
                ys = [r["bytes"] for r in rows]
                mx, my = statistics.fmean(xs), statistics.fmean(ys)
                slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum(
                    (x - mx) ** 2 for x in xs)
                print(f"fit: {(my - slope * mx) / 1e3:.0f} kB + {slope / 1e3:.0f} kB per input")
        if not args.skip_cpu:
            pipeline = []
            for k in range(args.repeat):
                start = time.process_time()
                source = rv_document(tmp)
                pipeline.append(time.process_time() - start)
            rv_cpu(source, tmp)  # warm: imports, font configuration
            floor_cpu()
            phases: dict[str, list[float]] = {}
            floors: dict[str, list[float]] = {}
            for _ in range(args.repeat):
                times, pages = rv_cpu(source, tmp)
                for key, value in times.items():
                    phases.setdefault(key, []).append(value)
                for key, value in floor_cpu().items():
                    floors.setdefault(key, []).append(value)
            pdf = [a + b for a, b in zip(phases["pdf_html"], phases["pdf"])]
            print(f"RV sample report, {pages} A4 pages, CPU over {args.repeat} runs:")
            print(f"  pipeline (run --json)       {spread(pipeline)}")
            print(f"  HTML (figures, template)    {spread(phases['html'])}")
            print(f"  PDF: its HTML (PNG figures) {spread(phases['pdf_html'])}")
            print(f"       the PDF (write_pdf)    {spread(phases['pdf'])}")
            print(f"         WeasyPrint layout    {spread(phases['layout'])}")
            print(f"         WeasyPrint write     {spread(phases['write'])}")
            print(f"       total (HTML + PDF)     {spread(pdf)}")
            print(f"  floor: WeasyPrint, trivial page {spread(floors['weasyprint'])}; "
                  f"matplotlib, empty figure {spread(floors['figure'])}")
            ratio = statistics.median(pdf) / statistics.median(floors["weasyprint"])
            print(f"  PDF total / trivial page: {ratio:.0f}x (medians)")
            compiled: dict[str, list[float]] = {}
            for k in range(args.repeat):
                for kind, value in template_cpu(tmp / f"compiled-{k}").items():
                    compiled.setdefault(kind, []).append(value)
            print(f"  templates, in a new process: compiled {spread(compiled['compiled'])}; "
                  f"from the cache {spread(compiled['cached'])}")
            process = process_cpu(source, tmp, args.repeat)
            print(f"  whole process, tolalloc report --pdf: CPU {spread(process['tool cpu'])}, "
                  f"wall {spread(process['tool wall'])}")
            print(f"    floor, the libraries imported:  CPU {spread(process['floor cpu'])}, "
                  f"wall {spread(process['floor wall'])}")
            ratio = statistics.median(process["tool cpu"]) / statistics.median(
                process["floor cpu"])
            print(f"    whole process / floor: {ratio:.1f}x (CPU medians)")
            if args.instructions:
                counts = process_instructions(source, tmp)
                print(f"  whole process, instructions (callgrind): {counts['tool'] / 1e9:.3f}e9; "
                      f"floor {counts['floor'] / 1e9:.3f}e9; "
                      f"whole / floor {counts['tool'] / counts['floor']:.2f}x")
            if args.profile:
                profiler = cProfile.Profile()
                profiler.enable()
                write_pdf(render_html(source, now=NOW, raster=True), tmp / "rv.pdf")
                profiler.disable()
                stats = pstats.Stats(profiler, stream=sys.stdout)
                stats.sort_stats("cumulative").print_stats(
                    r"(htmlreport/\w+|weasyprint/(__init__|document|layout/__init__|css/__init__"
                    r"|formatting_structure/build|layout/table|draw/__init__|pdf/__init__)"
                    r"|tinyhtml5/parser|matplotlib/(figure|_constrained_layout)|PIL/Image)\.py:"
                    r"\d+\((_render|write_pdf|_run_figures|_image|parse|render|"
                    r"get_all_computed_styles|build_formatting_structure|layout_document|"
                    r"table_layout|draw_page|generate_pdf|write_pdf|draw|do_constrained_layout|"
                    r"save)\)")


if __name__ == "__main__":
    main()
