"""Workbook layer speed against its physical floor, openpyxl's own load and save.

For linear-stack workbooks of N contributor rows (tolalloc.template.build_workbook("linear",
...) saved with tolalloc.xlsxio.save_workbook(..., mark_as_output=False)), measured in the
same run, best of --repeat:

  read side
    floor load       openpyxl.load_workbook(path) (full, formulas as text)
    floor read-only  openpyxl's cheapest way to see both formulas and cached values: two
                     read_only loads (data_only False and True) iterating every row values_only
                     (the reader gets both from one pass over the sheet XML, tolalloc.iotools.xlsx)
    read_workbook    tolalloc.reader.read_workbook(path)
  run (not workbook I/O, shown for scale)
    pipeline.run     yield_method monte-carlo, 10^4 samples; report.to_dict separately
  write side (the floor and write_results called in turn, best of --repeat, wall and CPU)
    floor load       openpyxl.load_workbook(input)
    floor save       workbook.save of the results workbook (loaded back from the output)
    output floor     floor load + floor save: write_results must at least load the input
                     and save the results (the target, README "Benchmarks": within 1.2x)
    write_results    tolalloc.writer.write_results(result, out, overwrite=True, document=...)
    save cached      tolalloc.xlsxio.save_workbook(results workbook, cached_values=...) vs
                     workbook.save of the same workbook (the cost of the cached-value pass,
                     the atomic temporary file and the fsyncs)
  peak memory        tracemalloc peak of one write_results (a separate, untimed pass)
  far stray cells    write_results of the same run into a copy of the input with a value at
                     XFD1048576 and a note at XFD2 on Contributors, against the clean input
                     (the run is read from the clean copy: the reader's own cost with far
                     cells is measured by the read benchmark)

CPU times (time.process_time) are printed beside wall times: on a shared machine the wall
time of one process varies with its neighbours, its CPU time much less.

With --profile (default: the largest N) one write_results of that size runs under cProfile
and the functions with the most own time and the most cumulative time are printed.

Run: python benchmarks/bench_workbook.py [--rows 100 1000 5000] [--repeat 3] [--profile N]
     [--far N]
"""
from __future__ import annotations

import argparse
import cProfile
import dataclasses
import gc
import io
import math
import os
import pstats
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import openpyxl  # noqa: E402

from tolalloc import __version__, pipeline, reader, report, writer, xlsxio  # noqa: E402
from tolalloc.workers import collector_paused  # noqa: E402
from tolalloc.template import build_workbook  # noqa: E402

SETTINGS = {"model": "linear", "upper_limit": 1, "lower_limit": -1, "output_unit": "mm",
            "yield_method": "monte-carlo", "samples": 10000, "seed": 1}
DISTRIBUTIONS = ("uniform", "normal", "triangular")


def contributor_rows(count: int) -> list[dict]:
    """``count`` rows with small bands, alternating signs and distributions (deterministic)."""
    return [{"ID": f"C{j + 1:05d}", "Lower": -0.001 * (1 + j % 7), "Upper": 0.001 * (1 + j % 5),
             "Sensitivity": 1 if j % 2 == 0 else -1, "Distribution": DISTRIBUTIONS[j % 3]}
            for j in range(count)]


def best(function, repeat: int) -> tuple[float, object]:
    """Smallest wall time [s] of ``repeat`` calls, and the last call's result."""
    times, value = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        value = function()
        times.append(time.perf_counter() - start)
    return min(times), value


def read_only_floor(path: Path) -> None:
    """What any reader of the cells must at least do: openpyxl's read-only load, every row of
    every sheet iterated once (tolalloc's reader parses the sheet XML itself, once)."""
    workbook = openpyxl.load_workbook(path, read_only=True, data_only=False)
    try:
        for ws in workbook.worksheets:
            for _ in ws.iter_rows(values_only=True):
                pass
    finally:
        workbook.close()


def unzip_floor(path: Path) -> None:
    """The physical floor of reading a package: decompressing every part."""
    import zipfile

    with zipfile.ZipFile(path) as archive:
        for name in archive.namelist():
            archive.read(name)


def measure(count: int, folder: Path, repeat: int) -> dict:
    source = folder / f"linear-{count}.xlsx"
    out = folder / f"linear-{count}.results.xlsx"
    copy = folder / f"linear-{count}.copy.xlsx"
    figures = {"rows": count}
    figures["build"], workbook = best(
        lambda: build_workbook("linear", SETTINGS, contributor_rows(count)), 1)
    xlsxio.save_workbook(workbook, source, mark_as_output=False)
    figures["input_kb"] = source.stat().st_size / 1024

    figures["floor_load"], loaded = best(lambda: openpyxl.load_workbook(source), repeat)
    figures["floor_read_only"], _ = best(lambda: read_only_floor(source), repeat)
    figures["read"], project = best(lambda: reader.read_workbook(source), repeat)
    assert len(project.contributors) == count, len(project.contributors)

    figures["run"], result = best(lambda: pipeline.run(project), repeat)
    figures["document"], document = best(lambda: report.to_dict(result), repeat)

    written = writer.write_results(result, out, overwrite=True, document=document)
    figures["output_kb"] = out.stat().st_size / 1024
    figures["cached_cells"] = len(written.cached)
    results_book = openpyxl.load_workbook(out)
    figures["output_cells"] = {ws.title: sum(c.value is not None for row in ws.iter_rows()
                                             for c in row) for ws in results_book.worksheets}
    figures.update(interleaved({
        "load_floor": lambda: openpyxl.load_workbook(source),
        "write": lambda: writer.write_results(result, out, overwrite=True, document=document),
        "floor_save": lambda: results_book.save(copy),
        "paused_floor": lambda: paused(lambda: (openpyxl.load_workbook(source),
                                                results_book.save(copy))),
        "cached_save": lambda: xlsxio.save_workbook(
            results_book, copy, cached_values=written.cached, recalc_on_load=True)}, repeat))

    figures["phases"], figures["phases_total"] = phase_times(
        lambda: writer.write_results(result, out, overwrite=True, document=document))

    tracemalloc.start()
    writer.write_results(result, out, overwrite=True, document=document)
    figures["write_peak_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    return figures


def interleaved(functions: dict, repeat: int) -> dict[str, tuple[float, float]]:
    """name -> (best wall time, best CPU time) [s] of each function, the functions called in
    turn ``repeat`` times so that a busy neighbour slows them alike."""
    wall = {name: math.inf for name in functions}
    cpu = dict(wall)
    for _ in range(repeat):
        for name, function in functions.items():
            gc.collect()  # each call pays for its own garbage only
            start, start_cpu = time.perf_counter(), time.process_time()
            function()
            cpu[name] = min(cpu[name], time.process_time() - start_cpu)
            wall[name] = min(wall[name], time.perf_counter() - start)
    return {name: (wall[name], cpu[name]) for name in functions}


def paused(function):
    """``function()`` with the garbage collector paused, as write_results runs (the stricter
    floor: openpyxl's load and save gain from it too)."""
    with collector_paused():
        return function()


def far_cells(count: int, folder: Path, repeat: int) -> dict:
    """write_results into a copy of the input with stray far cells vs into the clean input."""
    source = folder / f"linear-{count}.xlsx"
    if not source.exists():
        xlsxio.save_workbook(build_workbook("linear", SETTINGS, contributor_rows(count)), source,
                             mark_as_output=False)
    stray = folder / f"linear-{count}.stray.xlsx"
    book = openpyxl.load_workbook(source)
    book["Contributors"]["XFD1048576"] = "stray"
    book["Contributors"]["XFD2"] = "note"
    book.save(stray)
    result = pipeline.run(reader.read_workbook(source))
    document = report.to_dict(result)
    moved = dataclasses.replace(result, project=dataclasses.replace(
        result.project, path=stray, input_sha256=None, cached_values={}, parsed_sheets=()))
    out = folder / f"linear-{count}.far.xlsx"
    figures = {"rows": count}
    figures.update({f"read_{name}": value for name, value in interleaved({
        "clean": lambda: reader.read_workbook(source),
        "stray": lambda: reader.read_workbook(stray),
        "unzip_stray": lambda: unzip_floor(stray)}, repeat).items()})
    for name, path in (("clean", source), ("stray", stray)):
        tracemalloc.start()
        reader.read_workbook(path)
        figures[f"read_{name}_peak_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
    figures.update(interleaved({
        "clean": lambda: writer.write_results(result, out, overwrite=True, document=document),
        "stray": lambda: writer.write_results(moved, out, overwrite=True, document=document)},
        repeat))
    for name, what in (("clean", result), ("stray", moved)):
        tracemalloc.start()
        writer.write_results(what, out, overwrite=True, document=document)
        figures[f"{name}_peak_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
    return figures


#: (label, module, attribute) of the steps of write_results timed by phase_times; nested
#: steps (indented labels) are included in their parent's time
PHASES = (("load_for_update", writer, "load_for_update"),
          ("  detect_losses", xlsxio, "detect_losses"),
          ("  read_cached_values", xlsxio, "read_cached_values"),
          ("  openpyxl.load_workbook", openpyxl, "load_workbook"),
          ("_annotate_contributors", writer, "_annotate_contributors"),
          ("  _output_start", writer, "_output_start"),
          ("  _row_comment", writer, "_row_comment"),
          ("_summary_sheet", writer, "_summary_sheet"),
          ("_allocation_sheet", writer, "_allocation_sheet"),
          ("_yield_sheet", writer, "_yield_sheet"),
          ("_sensitivity_sheet", writer, "_sensitivity_sheet"),
          ("_profile_sheet", writer, "_profile_sheet"),
          ("save_workbook", writer, "save_workbook"),
          ("  _post_process (cached values)", xlsxio, "_post_process"))


def phase_times(function) -> tuple[dict[str, float], float]:
    """Wall time [s] spent in each step of PHASES during ``function()``, and the total [s].

    Each step is wrapped in a timer for the call only; the originals are put back after.
    """
    spent = {label: 0.0 for label, _, _ in PHASES}
    originals = []

    def timed(label, original):
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                spent[label] += time.perf_counter() - start
        return wrapper

    for label, module, attribute in PHASES:
        original = getattr(module, attribute)
        originals.append((module, attribute, original))
        setattr(module, attribute, timed(label, original))
    try:
        start = time.perf_counter()
        function()
        total = time.perf_counter() - start
    finally:
        for module, attribute, original in originals:
            setattr(module, attribute, original)
    return spent, total


def profile_write(count: int, folder: Path, top: int = 18) -> str:
    """cProfile listing of one write_results of ``count`` rows (own time, then cumulative)."""
    source = folder / f"linear-{count}.xlsx"
    if not source.exists():
        xlsxio.save_workbook(build_workbook("linear", SETTINGS, contributor_rows(count)), source,
                             mark_as_output=False)
    result = pipeline.run(reader.read_workbook(source))
    document = report.to_dict(result)
    out = folder / f"linear-{count}.profiled.xlsx"
    profiler = cProfile.Profile()
    profiler.enable()
    writer.write_results(result, out, overwrite=True, document=document)
    profiler.disable()
    text = io.StringIO()
    stats = pstats.Stats(profiler, stream=text).strip_dirs()
    stats.sort_stats("tottime").print_stats(top)
    stats.sort_stats("cumulative").print_stats(top)
    return text.getvalue()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, nargs="+", default=[100, 1000, 5000],
                        help="contributor row counts (default 100 1000 5000)")
    parser.add_argument("--repeat", type=int, default=3, help="best of this many calls (default 3)")
    parser.add_argument("--profile", type=int, default=None,
                        help="rows of the cProfiled write (default the largest; 0: none)")
    parser.add_argument("--far", type=int, default=1000,
                        help="rows of the far-stray-cells comparison (default 1000; 0: none)")
    args = parser.parse_args()
    print(f"tolalloc {__version__}, openpyxl {openpyxl.__version__}, Python "
          f"{sys.version.split()[0]}; best of {args.repeat}; times in s")
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        results = [measure(count, folder, args.repeat) for count in args.rows]

        print("\nRead: floor = openpyxl.load_workbook(path); read-only floor = openpyxl's "
              "read-only load iterating every row once")
        print(f"{'rows':>6} {'input kB':>9} {'floor load':>11} {'ro floor':>9} "
              f"{'read_workbook':>14} {'/floor':>7} {'/ro floor':>10}")
        for f in results:
            print(f"{f['rows']:>6} {f['input_kb']:>9.0f} {f['floor_load']:>11.3f} "
                  f"{f['floor_read_only']:>9.3f} {f['read']:>14.3f} "
                  f"{f['read'] / f['floor_load']:>7.2f} {f['read'] / f['floor_read_only']:>10.2f}")

        print("\nRun (not workbook I/O): pipeline.run (monte-carlo, 10^4 samples), report.to_dict")
        print(f"{'rows':>6} {'run':>8} {'to_dict':>8}")
        for f in results:
            print(f"{f['rows']:>6} {f['run']:>8.3f} {f['document']:>8.3f}")

        print("\nWrite: output floor = openpyxl load of the input + workbook.save of the "
              "results; wall time (CPU time)")
        print(f"{'rows':>6} {'floor load':>15} {'floor save':>15} {'output floor':>15} "
              f"{'write_results':>15} {'ratio':>13} {'output kB':>10} {'peak MB':>8}")
        for f in results:
            floor = [f["load_floor"][k] + f["floor_save"][k] for k in (0, 1)]
            print(f"{f['rows']:>6} " + " ".join(
                f"{a:>6.2f} ({b:>6.2f})" for a, b in (f["load_floor"], f["floor_save"], floor,
                                                      f["write"]))
                  + f" {f['write'][0] / floor[0]:>5.2f} ({f['write'][1] / floor[1]:>4.2f})"
                  f" {f['output_kb']:>10.0f} {f['write_peak_mb']:>8.1f}")
        print("The same floor with the garbage collector paused, as write_results runs "
              "(tolalloc.workers.collector_paused): wall (CPU)")
        print(f"{'rows':>6} {'paused floor':>15} {'write_results':>15} {'ratio':>13}")
        for f in results:
            floor = f["paused_floor"]
            print(f"{f['rows']:>6} {floor[0]:>6.2f} ({floor[1]:>6.2f}) {f['write'][0]:>6.2f} "
                  f"({f['write'][1]:>6.2f}) {f['write'][0] / floor[0]:>5.2f} "
                  f"({f['write'][1] / floor[1]:>4.2f})")

        print("\nSave of the results workbook: xlsxio.save_workbook(cached_values) vs "
              "workbook.save (wall)")
        print(f"{'rows':>6} {'cached cells':>13} {'workbook.save':>14} {'save_workbook':>14} "
              f"{'ratio':>6}")
        for f in results:
            print(f"{f['rows']:>6} {f['cached_cells']:>13} {f['floor_save'][0]:>14.3f} "
                  f"{f['cached_save'][0]:>14.3f} {f['cached_save'][0] / f['floor_save'][0]:>6.2f}")

        print("\nWhere write_results spends its time [s] (one timed call; indented steps are "
              "part of the one above)")
        print(f"{'step':<32}" + "".join(f"{f['rows']:>9}" for f in results))
        for label, _, _ in PHASES:
            print(f"{label:<32}" + "".join(f"{f['phases'][label]:>9.3f}" for f in results))
        print(f"{'total write_results':<32}" + "".join(f"{f['phases_total']:>9.3f}"
                                                       for f in results))
        print("\nNon-empty cells of the results workbook, per sheet")
        for f in results:
            print(f"{f['rows']:>6}: " + ", ".join(f"{title} {cells}" for title, cells
                                                  in f["output_cells"].items()))

        if args.far:
            f = far_cells(args.far, folder, args.repeat)
            print(f"\nFar stray cells (XFD1048576 and XFD2 on Contributors), {f['rows']} rows: "
                  "write_results wall (CPU) [s], tracemalloc peak [MB]")
            print(f"  clean input  {f['clean'][0]:7.3f} ({f['clean'][1]:.3f})  "
                  f"{f['clean_peak_mb']:7.1f}")
            print(f"  stray cells  {f['stray'][0]:7.3f} ({f['stray'][1]:.3f})  "
                  f"{f['stray_peak_mb']:7.1f}   ratio {f['stray'][0] / f['clean'][0]:.2f}")
            print("  read_workbook wall (CPU) [s], tracemalloc peak [MB]; floor: unzipping every "
                  "part of the stray-cell file")
            print(f"  clean input  {f['read_clean'][0]:7.3f} ({f['read_clean'][1]:.3f})  "
                  f"{f['read_clean_peak_mb']:7.1f}")
            print(f"  stray cells  {f['read_stray'][0]:7.3f} ({f['read_stray'][1]:.3f})  "
                  f"{f['read_stray_peak_mb']:7.1f}   ratio {f['read_stray'][0] / f['read_clean'][0]:.2f}"
                  f"; unzip floor {f['read_unzip_stray'][0]:.3f} "
                  f"({f['read_stray'][0] / f['read_unzip_stray'][0]:.1f}x)")

        rows = max(args.rows) if args.profile is None else args.profile
        if rows:
            print(f"\ncProfile of one write_results, {rows} rows")
            print(profile_write(rows, folder))


if __name__ == "__main__":
    main()
