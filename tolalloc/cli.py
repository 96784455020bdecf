"""Command line: arguments -> API call (tolalloc.api) -> exit code. It prints (with batch_cli
and cli_common).

Exit status: 0 success, 2 bad input (nothing written), 3 allocation infeasible or failed,
1 unexpected error.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

# The model's matrices are small: threaded BLAS only adds start-up cost and, on a busy
# machine, stalls (measured 16x slower Monte Carlo). OpenBLAS reads these once, when numpy
# first loads it, which the imports below do; a pool's worker processes inherit them.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

from . import __version__, api
from .batch_cli import add_parser as add_batch_parser, command as batch_command
from .budget import seconds
from .cli_common import bad_overrides, count, megabytes, read_limits
from .errors import TolallocError
from .parallel import open_executor
from .schema import MODELS
from .watch import watch as watch_workbook


def setting(text: str) -> tuple[str, str]:
    """``KEY=VALUE`` of ``--set``; the value is read later like a Settings cell."""
    key, equals, value = text.partition("=")
    if not equals or not key.strip() or not value.strip():
        raise argparse.ArgumentTypeError(f"{text!r} is not KEY=VALUE (for example "
                                         "pin_radius=3)")
    return key.strip(), value.strip()


def build_parser() -> argparse.ArgumentParser:
    """The ``tolalloc`` command line's parser, every command with its options (what
    :func:`main` parses; for documentation and completion tools)."""
    parser = argparse.ArgumentParser(
        prog="tolalloc",
        description="Tolerance allocation for precision reducers and linear stacks, from Excel.")
    parser.add_argument("--version", action="version", version=f"tolalloc {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    check = commands.add_parser("check", help="validate workbooks and report what was read")
    check.add_argument("files", nargs="+", type=Path,
                       help="the workbooks (.xlsx, .xlsm, .xls, .ods, .csv)")
    _reading_options(check)

    run = commands.add_parser("run", help="evaluate the stack (and allocate, simulate)")
    run.add_argument("file", type=Path, help="the workbook (.xlsx, .xlsm, .xls, .ods, .csv)")
    _reading_options(run)
    run.add_argument("--json", action="store_true",
                     help="print one JSON object on stdout and nothing else")
    run.add_argument("--samples", type=count, help="Monte Carlo samples (overrides the sheet; 1e6 "
                     "works)")
    run.add_argument("--seed", type=int, help="random seed (overrides the sheet)")
    run.add_argument("--rare", action="store_true", default=None,
                     help="also estimate each side's failure rate at ppm with its interval "
                          "(as the Settings key rare_yield = yes)")
    run.add_argument("--sobol", action="store_true", default=None,
                     help="also compute each contributor's Sobol first-order and total indices "
                          "with intervals (as the Settings key sobol = yes)")
    run.add_argument("-o", "--output", type=Path,
                     help="results workbook to write (default: IN.results.xlsx beside the input)")
    run.add_argument("--in-place", action="store_true",
                     help="write the results into the input workbook itself (a backup is kept)")
    run.add_argument("--force", action="store_true",
                     help="replace an output file that tolalloc did not write; with --in-place, "
                          "accept losing what openpyxl cannot keep (shapes, VBA, ...)")
    run.add_argument("--no-output", action="store_true",
                     help="write no workbook; only print the results")
    run.add_argument("-j", "--jobs", type=int, metavar="N",
                     help="Monte Carlo in N processes (default: threads on every core)")
    run.add_argument("--scheduler", metavar="ADDRESS",
                     help="Monte Carlo on a Dask cluster: 'local' or an address such as "
                          "tcp://host:8786 (the dask extra)")
    run.add_argument("--report", type=Path, metavar="REPORT.html",
                     help="also write the HTML report of this run")
    run.add_argument("--report-pdf", type=Path, metavar="REPORT.pdf",
                     help="also write the report as a PDF (WeasyPrint)")

    watch = commands.add_parser("watch", help="re-run a workbook every time it is saved")
    watch.add_argument("file", type=Path, help="the workbook to follow")
    watch.add_argument("-o", "--output", type=Path,
                       help="results workbook to write (default: IN.results.xlsx beside it)")
    watch.add_argument("--samples", type=count, help="Monte Carlo samples (overrides the sheet)")
    watch.add_argument("--seed", type=int, help="random seed (overrides the sheet)")
    watch.add_argument("--force", action="store_true",
                       help="replace an output file that tolalloc did not write")
    _reading_options(watch)
    add_batch_parser(commands)

    report = commands.add_parser("report", help="write the HTML (and PDF) report of a results "
                                 "workbook, a JSON document or a batch output")
    report.add_argument("source", type=Path,
                        help="RESULT.xlsx, RESULT.json (tolalloc run --json), a batch JSON or "
                             "summary workbook, or a batch output folder")
    report.add_argument("-o", "--output", type=Path, metavar="REPORT.html",
                        help="the HTML report to write")
    report.add_argument("--pdf", type=Path, metavar="REPORT.pdf",
                        help="the PDF report to write (WeasyPrint)")
    report.add_argument("--paper", choices=("A4", "Letter"), default="A4",
                        help="page size of the PDF and of printing (default A4)")
    report.add_argument("--force", action="store_true",
                        help="replace a report file that tolalloc did not write")
    report.add_argument("--max-part-mb", type=megabytes, metavar="MB",
                        help="largest uncompressed part of a results workbook read (default "
                             "256 MB); the other read limits rise in proportion")

    new = commands.add_parser("new", help="write a blank template")
    new.add_argument("model", choices=MODELS + ("linear-stack",), help="which template")
    new.add_argument("output", type=Path, help="where to write it (.xlsx)")
    new.add_argument("--force", action="store_true", help="replace an existing file")
    return parser


def _reading_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("reading a workbook without Settings, or a stranger's layout")
    group.add_argument("--model", choices=MODELS, help="the model (overrides the Settings sheet)")
    group.add_argument("--lower", type=float, metavar="L", help="lower limit of the output window")
    group.add_argument("--upper", type=float, metavar="U", help="upper limit of the output window")
    group.add_argument("--set", type=setting, action="append", default=[], metavar="KEY=VALUE",
                       help="a Settings key and its value, as in the Settings sheet (overrides "
                            "it; repeatable): --set pin_radius=3 --set criterion=statistical")
    group.add_argument("--columns", type=Path, metavar="FILE",
                       help="map the sheet's headers onto tolalloc's: one 'their header, our "
                            "column' per line")
    group.add_argument("--max-part-mb", type=megabytes, metavar="MB",
                       help="largest uncompressed workbook part read (default 256 MB); the "
                            "other read limits (cells, lines) rise in proportion")


def _executor(args):
    """The Monte Carlo's executor for --jobs / --scheduler (tolalloc.parallel), or nothing."""
    if not (args.jobs or args.scheduler):
        return contextlib.nullcontext()
    return open_executor(args.jobs, args.scheduler)


def _load_options(args) -> dict:
    """The reading options of the command line as :func:`tolalloc.api.load` and
    :func:`tolalloc.api.check` take them."""
    return dict(model=args.model, lower=args.lower, upper=args.upper, columns=args.columns,
                limits=read_limits(args.max_part_mb), settings=args.set)


class ProgressBar:
    """A one-line progress bar on stderr, shown only once a run has taken over ``delay`` s."""

    def __init__(self, stream=None, delay: float = 1.0, width: int = 30):
        self.stream = stream or sys.stderr
        self.delay, self.width = delay, width
        self.start = time.monotonic()
        self.shown = False

    def __call__(self, done: int, total: int) -> None:
        elapsed = time.monotonic() - self.start
        if elapsed < self.delay and not self.shown:
            return
        self.shown = True
        filled = int(self.width * done / max(total, 1))
        rate = done / elapsed if elapsed > 0 else 0.0
        self.stream.write(f"\r  Monte Carlo [{'#' * filled}{'.' * (self.width - filled)}] "
                          f"{done:,}/{total:,} samples, {rate:,.0f}/s")
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()


def _error(error: TolallocError, as_json: bool = False) -> int:
    problems = getattr(error, "problems", None) or [str(error)]
    if as_json:  # --json promises one object on stdout, also when the input is bad
        print(json.dumps({"error": {"type": type(error).__name__, "exit_code": error.exit_code,
                                    "problems": problems}}, indent=2))
    label = "error" if len(problems) == 1 else f"{len(problems)} problems"
    print(f"tolalloc: {label}:", file=sys.stderr)
    for problem in problems:
        print(f"  {problem}", file=sys.stderr)
    return error.exit_code


def _check(args) -> int:
    """Check every file; each is reported on its own, the worst exit status is returned."""
    status = 0
    for path in args.files:
        try:
            _check_one(path, args)
        except TolallocError as error:
            status = max(status, error.exit_code)
            _error(error)
    return status


def _check_one(path: Path, args) -> None:
    read = api.check(path, **_load_options(args))
    print(f"{path}: OK ({read.model}, {read.contributors} contributors, unit {read.unit})")
    if read.geometry is not None:
        g = read.geometry
        counts = ", ".join(f"stage {stage[-1]}: {rows}" for stage, rows in read.stage_rows)
        print(f"  geometry: K1 {g.shortening_coefficient:.6g}, Zp {g.pin_count}, ratio "
              f"{g.ratio:g}, r1 {g.sun_pitch_radius:g} mm, a0 {g.center_distance:g} mm; {counts}")
    if read.outputs:  # the Settings' window is open: each output has its own
        print(f"  {len(read.outputs)} outputs; method {read.method}; yield by "
              f"{read.yield_method}")
        for name, lower, upper, unit in read.outputs:
            print(f"  output {name}: window [{lower:g}, {upper:g}] {unit}")
    else:
        print(f"  window [{read.lower_limit:g}, {read.upper_limit:g}] {read.unit}; method "
              f"{read.method}; yield by {read.yield_method}")
    if read.estimate is not None:
        label = ("Monte Carlo" if read.estimate.runs or read.estimate.what_if_samples
                 else "time")
        headline, *parts = (read.estimate.lines() if read.outputs
                            else [read.estimate.describe()])
        print(f"  {label}: {headline}; the limit is max_seconds = "
              f"{seconds(read.max_seconds)} s")
        for part in parts:
            print(f"    {part}")
    for note in read.notes:
        print(f"  note: {note}")
    for warning in read.warnings:
        print(f"  warning: {warning}")


def _run(args) -> int:
    if bad_overrides(args):
        return 2
    if args.no_output and (args.output or args.in_place):
        print("tolalloc: error: --no-output cannot be combined with -o or --in-place",
              file=sys.stderr)
        return 2
    if args.in_place and args.output:
        print("tolalloc: error: --in-place writes the input itself; drop -o", file=sys.stderr)
        return 2
    # before a long run
    api.check_report(args.report, args.report_pdf, args.file, overwrite=args.force)
    book = api.load(args.file, **_load_options(args))
    if book.project.outputs:
        return _run_outputs(args, book)
    # a progress bar only for a person watching: not with --json, not into a pipe or file
    progress = ProgressBar() if not args.json and sys.stdout.isatty() else None
    with _executor(args) as parallel:  # the numbers do not depend on where the chunks run
        extra = {} if parallel is None or parallel.executor is None else dict(
            executor=parallel.executor, workers=parallel.workers)
        result = book.run(samples=args.samples, seed=args.seed, progress=progress,
                          rare_yield=args.rare, sobol=args.sobol, **extra)
    for text in result.run.errors:  # design errors reach stderr even with --json
        print(f"tolalloc: error: {text}", file=sys.stderr)
    _print_run(args, result, _write_results(args, result), _write_report(args, result))
    return result.run.exit_code


def _write_results(args, result):
    """The results workbook a run writes unless --no-output (what it could not keep of the
    input said on stderr); None without one."""
    if args.no_output:
        return None
    written = result.write(args.output, in_place=args.in_place, overwrite=args.force)
    for loss in written.losses:
        print(f"tolalloc: warning: {loss}", file=sys.stderr)
    return written


def _write_report(args, result) -> list:
    """The HTML / PDF report files --report and --report-pdf ask for (none without them)."""
    if args.report is None and args.report_pdf is None:
        return []
    files = result.report(args.report, args.report_pdf, overwrite=args.force)
    return [p for p in (files.html, files.pdf) if p is not None]


def _print_run(args, result, written, reported=()) -> None:
    """A run's JSON, or its summary and the files written."""
    if args.json:
        print(result.to_json())
        return
    print(result.summary())
    if written is not None:
        backup = f" (backup {written.backup})" if written.backup else ""
        print(f"wrote {written.path}{backup}")
    for path in reported:
        print(f"wrote {path}")


def _run_outputs(args, book) -> int:
    """``tolalloc run`` of a workbook with an Outputs sheet: the roll-up and the joint yield
    (summary or JSON), the results workbook (tolalloc.writer.write_outputs_results) and the
    report (the roll-up, the joint yield, then each output's own sections)."""
    with _executor(args) as parallel:
        extra = {} if parallel is None or parallel.executor is None else dict(
            executor=parallel.executor, workers=parallel.workers)
        result = book.run_outputs(samples=args.samples, seed=args.seed, rare_yield=args.rare,
                                  sobol=args.sobol, **extra)
    for text in result.errors:
        print(f"tolalloc: error: {text}", file=sys.stderr)
    _print_run(args, result, _write_results(args, result), _write_report(args, result))
    return result.exit_code


def _watch(args) -> int:
    """Run now and after every save; a bad save is reported and the watch goes on."""
    if bad_overrides(args):
        return 2

    def once(path: Path) -> None:
        stamp = time.strftime("%H:%M:%S")
        try:
            result = api.load(path, **_load_options(args)).run(samples=args.samples,
                                                              seed=args.seed)
            written = result.write(args.output, overwrite=args.force)
        except TolallocError as error:
            print(f"[{stamp}] {path.name}: not run", file=sys.stderr)
            _error(error)
            return
        print(f"[{stamp}] {result.verdict.headline}")
        print(f"[{stamp}] wrote {written.path}")
        sys.stdout.flush()

    print(f"watching {args.file} (save it to re-run; Ctrl-C stops)")
    watch_workbook(args.file, once)
    print(f"stopped watching {args.file}")
    return 0


def _report(args) -> int:
    if args.output is None and args.pdf is None:
        print("tolalloc: error: say where to write the report: -o REPORT.html and/or "
              "--pdf REPORT.pdf", file=sys.stderr)
        return 2
    files = api.report(args.source, args.output, args.pdf, paper=args.paper, overwrite=args.force,
                   limits=read_limits(args.max_part_mb))
    for note in files.notes:
        print(f"tolalloc: note: {note}", file=sys.stderr)
    for path in (files.html, files.pdf):
        if path is not None:
            print(f"wrote {path}")
    return 0


def _new(args) -> int:
    template = api.new(args.model, args.output, overwrite=args.force)
    print(f"wrote {template.path} ({template.model} template)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``tolalloc`` command; returns the exit status."""
    args = build_parser().parse_args(argv)
    handler = {"check": _check, "run": _run, "batch": batch_command, "new": _new,
               "report": _report, "watch": _watch}[args.command]
    try:
        return handler(args)
    except TolallocError as error:
        return _error(error, as_json=getattr(args, "json", False))
    except BrokenPipeError:  # `tolalloc run ... | head`: the reader left, nothing is wrong
        sys.stdout = open(os.devnull, "w")
        return 0
    except KeyboardInterrupt:  # the atomic writers leave nothing behind (xlsxio)
        print("tolalloc: interrupted; nothing was written", file=sys.stderr)
        return 130
    except Exception as error:  # a bug: say so in one line; the traceback only when asked
        if os.environ.get("TOLALLOC_DEBUG"):
            raise
        print(f"tolalloc: internal error ({type(error).__name__}: {error}); this is a bug in "
              "tolalloc, please report it with the workbook (TOLALLOC_DEBUG=1 shows the "
              "traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
