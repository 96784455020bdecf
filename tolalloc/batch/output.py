"""The outputs of a batch: the checks of its output folder and summary path, the summary
workbook, CSV and JSON, the folder's manifest, and the summary for people.

Outputs
-------
``-o OUTDIR`` (a folder): ``STEM.results.xlsx`` (the annotated results workbook; for a build a
copy of the base with the suppliers' values and a Taken from column) and ``STEM.json`` (its
``tolalloc run --json`` document with the parts ``build``, ``measured``, ``as_measured``,
``batch``) per input, and the summary as ``summary.xlsx``, ``summary.csv`` and
``summary.json``: one row per input, sorted worst yield first (inputs without a yield last):
file, supplier, kind, status, verdict, yield with its 95 % interval, ppm below / above, the
same as measured, worst case, Monte Carlo mean and sigma, the top three contributors with
their supplier, rows below the Cpk target, allocation status, base rows no supplier gave, the
first problem, and the provenance (model, unit, window, seed, samples, file names, SHA-256).
``-o SUMMARY.xlsx`` (a file) writes only the summary workbook, as before; the ``--json``
document's ``output`` is then that file (with a folder: the folder, and ``summary_files``).
STEM is the input's name (``A+B`` for a combination) made safe by
:func:`~tolalloc.batch.plan.output_stem`: in Unicode NFC, unique ignoring case and normalisation (``-2``, ``-3``: macOS and Windows see
``café`` in NFC and in NFD, or ``A`` and ``a``, as one file), and shortened with a hash when
the folder's file system could not hold ``.STEM.results.xlsx.xxxxxxxx.tmp``. The folder's
old ``manifest.json`` is removed before anything is written and the new one is written last
(:mod:`tolalloc.manifest`: the run, every file written with its SHA-256), so a run killed
half-way leaves a folder that reads as incomplete. Every file is written atomically
(:func:`tolalloc.files.write_atomic`); a link planted in the folder is refused without
``--force`` and replaced, never written through, with it.

The summary workbook's sheets are laid out like the writer's result sheets (title row 1,
explanation row 2, provenance row 3, table header in row :data:`tolalloc.sheets.HEADER_ROW`,
so ``pandas.read_excel(header=4)`` reads each): ``Consolidated`` (the table and a chart of the
yields with their intervals), ``Histograms`` (each input's Monte Carlo histogram with a live
density column, one overlay chart per output unit, as the earlier Yield report had them),
``Cpk below target``, ``Capability`` (every measured row),
``Row sources`` (which file and cell every row of every build came from) and ``Problems``
(every problem of every failed input, and the files skipped). Every number is taken from the
inputs' documents; text from the inputs is written as text, never as a formula
(:func:`tolalloc.sheets.set_value`), and a CSV text field that begins with = + - @ tab or CR is
prefixed with an apostrophe and every text field is quoted (OWASP, "CSV injection").
"""
from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

from openpyxl import Workbook
from openpyxl.chart import BarChart, LineChart, Reference, ScatterChart, Series
from openpyxl.chart.series import SeriesLabel
from openpyxl.styles import Alignment
from openpyxl.utils import get_column_letter
from openpyxl.worksheet.worksheet import Worksheet

from .. import __version__
from ..errors import InputError, OutputError
from ..files import is_tolalloc_output, write_atomic
from ..formatting import percent, percent_to
from ..iotools import open_regular, read_regular
from ..manifest import MANIFEST, write_manifest
from ..sheets import (FORMULA_TRIGGERS, HEADER_ROW, LIMIT_FILL, LIMIT_FONT, OUTPUT_FORMAT,
                      TOP_FILL, YIELD_FORMAT, Book, Column, Formula, finish_chart, heading,
                      release)
from ..workers import collector_paused
from ..xlsxio import check_output_path, save_workbook
from .result import OUTPUT_ERROR, WORKBOOK, BatchEntry, BatchResult

CONSOLIDATED_SHEET = "Consolidated"
HISTOGRAM_SHEET = "Histograms"
CPK_SHEET = "Cpk below target"
CAPABILITY_SHEET = "Capability"
SOURCES_SHEET = "Row sources"
PROBLEMS_SHEET = "Problems"
#: the summary files of an output folder
SUMMARY_FILES = ("summary.xlsx", "summary.csv", "summary.json")

#: top contributors named per input
TOP_ROWS = 3

WRAPPED = Alignment(wrap_text=True, vertical="top")
PPM_FORMAT = "#,##0.0"
CPK_FORMAT = "0.000"
DENSITY_FORMAT = "0.000"
#: distinct line colours of the histogram overlay (the Office palette, then darker shades)
LINE_COLOURS = ("2F5597", "ED7D31", "70AD47", "7030A0", "FFC000", "C00000", "00B0F0",
                "7F6000", "375623", "843C0C")


# ---------------------------------------------------------------------------------------------
# the output folder
# ---------------------------------------------------------------------------------------------

def write_in_folder(path: Path, data: bytes) -> None:
    """Write one of the batch's files in its output folder (checked by
    :func:`check_output_folder`): atomically, and a link planted there is replaced, never
    written through."""
    write_atomic(path, data, follow_link=False)


def _ours_json(path: Path) -> bool:
    try:
        with open_regular(path) as stream:
            head = stream.read(4096).decode("utf-8", "replace")
    except (OSError, InputError, UnicodeDecodeError):
        return False
    return '"name": "tolalloc"' in head or '"name":"tolalloc"' in head


def check_output_folder(folder: str | os.PathLike, stems: Sequence[str] = (), *,
                        overwrite: bool = False) -> Path:
    """Check (before a long batch) that the output folder may take the batch's files; create
    it when missing (its parent must exist). Return it.

    Raises
    ------
    OutputError  if it is a file, its parent is missing, or a file there the batch would
        replace was not written by tolalloc (without ``overwrite``)
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"The output '{folder}' is a file; -o takes a folder (or a summary "
                          "workbook ending in .xlsx).")
    if not folder.exists():
        if not folder.parent.is_dir():
            raise OutputError(f"The folder '{folder.parent}' does not exist; create it or choose "
                              "another output folder with -o.")
        folder.mkdir()
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"The folder '{folder}' is not writable; choose another with -o.")
    if overwrite:  # links and pipes there are replaced, never written through (write_in_folder)
        return folder
    theirs = []
    checks = ([(f"{s}.results.xlsx", is_tolalloc_output) for s in stems]
              + [("summary.xlsx", is_tolalloc_output)]
              + [(f"{s}.json", _ours_json) for s in stems] + [("summary.json", _ours_json),
                                                              ("summary.csv", is_summary_csv),
                                                              (MANIFEST, _ours_json)])
    for name, ours in checks:
        path = folder / name
        try:
            if path.is_symlink():
                theirs.append(f"{name} (a symbolic link)")
            elif path.exists() and not (path.is_file() and ours(path)):  # is_file: a stat
                theirs.append(name)
        except OSError as error:
            raise OutputError(f"'{path}' cannot be used ({error.strerror or error}); choose "
                              "another folder with -o.") from None
    if theirs:
        raise OutputError(f"'{folder}' holds files tolalloc did not write that the batch would "
                          f"replace ({', '.join(theirs[:5])}{' ...' if len(theirs) > 5 else ''}); "
                          "pass --force to replace them, or choose another folder with -o.")
    return folder


# ---------------------------------------------------------------------------------------------
# the summary: one table for xlsx, csv and json
# ---------------------------------------------------------------------------------------------

CONSOLIDATED = (
    Column("File", 30), Column("Supplier", 18), Column("Kind", 11), Column("Status", 13),
    Column("Verdict", 9), Column("Yield", 10, YIELD_FORMAT),
    Column("Yield 95 % low", 10, YIELD_FORMAT), Column("Yield 95 % high", 10, YIELD_FORMAT),
    Column("ppm below", 10, PPM_FORMAT), Column("ppm above", 10, PPM_FORMAT),
    Column("As-measured yield", 10, YIELD_FORMAT),
    Column("As-measured 95 % low", 10, YIELD_FORMAT),
    Column("As-measured 95 % high", 10, YIELD_FORMAT),
    Column("As-measured ppm below", 10, PPM_FORMAT),
    Column("As-measured ppm above", 10, PPM_FORMAT),
    Column("Worst-case min", 10, OUTPUT_FORMAT), Column("Worst-case max", 10, OUTPUT_FORMAT),
    Column("Mean", 9, OUTPUT_FORMAT), Column("Sigma", 9, OUTPUT_FORMAT),
    Column("Top contributor 1", 34), Column("Top contributor 2", 34),
    Column("Top contributor 3", 34), Column("Rows below Cpk target", 10),
    Column("Allocation", 11), Column("Base rows kept", 9), Column("First problem", 60),
    Column("Verdict reason", 60), Column("Model", 11), Column("Unit", 7),
    Column("Lower limit", 9, OUTPUT_FORMAT), Column("Upper limit", 9, OUTPUT_FORMAT),
    Column("Nominal", 9, OUTPUT_FORMAT), Column("RSS min", 9, OUTPUT_FORMAT),
    Column("RSS max", 9, OUTPUT_FORMAT), Column("Yield bands", 10),
    Column("Samples", 9, "#,##0"), Column("Seed", 11, "0"), Column("Results workbook", 30),
    Column("JSON document", 26), Column("Path", 40), Column("SHA-256", 66))
CPK_TABLE = (
    Column("File", 30), Column("Row", 30), Column("Made by", 18), Column("n", 6, "0"),
    Column("Cpk", 8, CPK_FORMAT), Column("Cpk 95 % low", 9, CPK_FORMAT),
    Column("Cpk 95 % high", 9, CPK_FORMAT), Column("Ppk", 8, CPK_FORMAT),
    Column("Cpk target", 8, CPK_FORMAT), Column("Distribution", 13), Column("Warning", 70))
CAPABILITY_TABLE = (
    Column("File", 30), Column("Row", 30), Column("Supplier", 18), Column("n", 6, "0"),
    Column("Mean [mm]", 11, "0.000000"), Column("Std [mm]", 11, "0.000000"),
    Column("Cp", 8, CPK_FORMAT), Column("Cp 95 % low", 8, CPK_FORMAT),
    Column("Cp 95 % high", 8, CPK_FORMAT), Column("Cpk", 8, CPK_FORMAT),
    Column("Cpk 95 % low", 8, CPK_FORMAT), Column("Cpk 95 % high", 8, CPK_FORMAT),
    Column("Pp", 8, CPK_FORMAT), Column("Ppk", 8, CPK_FORMAT),
    Column("Ppk 95 % low", 8, CPK_FORMAT), Column("Ppk 95 % high", 8, CPK_FORMAT),
    Column("Normality", 10), Column("AD A²", 9, "0.000"), Column("AD p-value", 9, "0.000"),
    Column("Distribution", 13),
    Column("Below target", 8), Column("Warning", 70))
# headers of its own (Histogram file, Output unit), so pandas reads the table unrenamed
HISTOGRAM_TABLE = (
    Column("Histogram file", 30), Column("Output unit", 8),
    Column("Bin lower", 10, OUTPUT_FORMAT), Column("Bin upper", 10, OUTPUT_FORMAT),
    Column("Count", 8), Column("Samples", 9, "#,##0"), Column("Bin centre", 10, OUTPUT_FORMAT),
    Column("Density", 10, DENSITY_FORMAT))
SOURCE_TABLE = (Column("File", 30), Column("Row", 30), Column("From", 30), Column("Cell", 18),
                Column("Matched by", 9), Column("Supplier", 18))
PROBLEMS = (Column("File", 30), Column("Status", 13), Column("Problem", 100),
            Column("Path", 40))

#: header texts of each sheet's table (row :data:`~tolalloc.sheets.HEADER_ROW`)
CONSOLIDATED_COLUMNS = tuple(c.header for c in CONSOLIDATED)
CPK_COLUMNS = tuple(c.header for c in CPK_TABLE)
CAPABILITY_COLUMNS = tuple(c.header for c in CAPABILITY_TABLE)
HISTOGRAM_COLUMNS = tuple(c.header for c in HISTOGRAM_TABLE)
SOURCE_COLUMNS = tuple(c.header for c in SOURCE_TABLE)
PROBLEM_COLUMNS = tuple(c.header for c in PROBLEMS)


def is_summary_csv(path: Path) -> bool:
    """A batch summary CSV written by tolalloc (its header row is the Consolidated table's)."""
    if path.suffix.lower() != ".csv":
        return False
    try:
        with open_regular(path) as stream:
            line = stream.readline().decode("utf-8-sig")
        first = next(csv.reader([line]), [])
    except (OSError, InputError, UnicodeDecodeError):
        return False
    return tuple(first[:4]) == CONSOLIDATED_COLUMNS[:4]


def _ppm(share) -> float | None:
    return None if share is None else share * 1e6


def _pair(value) -> list:
    return list(value) if isinstance(value, (list, tuple)) and len(value) == 2 else [None, None]


def _top_text(item: dict) -> str | None:
    if not item:
        return None
    who = f" ({item['supplier']})" if item.get("supplier") else ""
    share = item.get("share")
    return f"{item['id']}{who} {share:.1%}" if share is not None else f"{item['id']}{who}"


def _row(entry: BatchEntry, folder: Path | None) -> list:
    d = entry.to_dict()
    limits, worst, rss = d["limits"] or {}, d["worst_case"] or {}, d["rss"] or {}
    interval = _pair(d["yield_ci95"])
    measured = d["as_measured"] or {}
    measured_interval = _pair(measured.get("yield_ci95"))
    top = (d["top"] + [{}] * TOP_ROWS)[:TOP_ROWS]
    files = d["files"] or []
    digest = "; ".join(f["sha256"] for f in files if f.get("role") != "base" and f.get("sha256"))
    verdict = d["verdict"] or {}
    return [d["name"], d["supplier"], d["kind"], d["status"],
            (verdict.get("status") or "").upper() or None, d["yield"], interval[0], interval[1],
            _ppm(d["below_lower"]), _ppm(d["above_upper"]), measured.get("yield"),
            measured_interval[0], measured_interval[1], _ppm(measured.get("below_lower")),
            _ppm(measured.get("above_upper")), worst.get("min"), worst.get("max"), d["mean"],
            d["std"], *[_top_text(t) for t in top],
            len(d["below_cpk_target"]) if d["measured"] else None, d["allocation_status"],
            d["kept"] if entry.kind != WORKBOOK else None,
            entry.problems[0] if entry.problems else None, verdict.get("reason"), d["model"],
            d["unit"], limits.get("lower"), limits.get("upper"), d["nominal"], rss.get("min"),
            rss.get("max"), d["bands"], d["samples"], d["seed"], d.get("output"), d.get("json"),
            d["path"], digest or None]


def summary_table(batch: BatchResult) -> tuple[tuple[str, ...], list[list]]:
    """(headers, rows) of the Consolidated table, worst yield first (module docstring)."""
    return CONSOLIDATED_COLUMNS, [_row(e, batch.folder) for e in batch.ranked()]


def _table(book: Book, ws: Worksheet, name: str, left: int, columns: Sequence[Column],
           rows: Sequence[Sequence]) -> None:
    book.table(ws, name, HEADER_ROW, left, columns, rows, keep_wider=False)
    ws.row_dimensions[HEADER_ROW].height = 45


def check_summary_path(path: str | os.PathLike, inputs: Sequence[str | os.PathLike] = (),
                       overwrite: bool = False) -> Path:
    """Check that a summary workbook may be written to ``path`` (before a long batch).

    The checks of :func:`tolalloc.xlsxio.check_output_path`: not an input, .xlsx, a writable
    folder, not open elsewhere, and an existing file only if tolalloc wrote it or
    ``overwrite``.

    Raises
    ------
    OutputError  naming the reason and the fix
    """
    path, inputs = Path(path), [Path(p) for p in inputs]
    if path.suffix.lower() != ".xlsx":
        raise OutputError(f"The summary '{path}' must end in .xlsx; choose another name with -o.")
    for source in inputs:
        same = (os.path.samefile(path, source) if path.exists() and source.exists()
                else path.resolve() == source.resolve())
        if same:
            raise OutputError(f"The summary '{path}' is one of the input workbooks; tolalloc "
                              "never overwrites an input. Choose another file with -o.")
    return check_output_path(path, input_path=inputs[0] if inputs else path.with_suffix(".in"),
                             overwrite=overwrite)


def write_batch_summary(batch: BatchResult, path: str | os.PathLike, *, overwrite: bool = False,
                        now: datetime | None = None) -> Path:
    """Write the summary workbook of ``batch`` to ``path`` (module docstring); return it.

    Raises
    ------
    OutputError  if ``path`` is one of the inputs, is not .xlsx, or exists and was not written
        by tolalloc while ``overwrite`` is false (and the other checks of
        :func:`tolalloc.xlsxio.check_output_path`)
    """
    path = check_summary_path(path, [e.path for e in batch.entries], overwrite)
    moment = _moment(now)
    with collector_paused():
        _write_summary(batch, path, moment)
    return path


def _moment(now: datetime | None) -> datetime:
    moment = (now or datetime.now()).replace(microsecond=0)
    if moment.tzinfo is not None:  # spreadsheets store local wall-clock times
        moment = moment.astimezone().replace(tzinfo=None)
    return moment


def csv_text(value) -> object:
    """A CSV field: text that a spreadsheet would read as a formula gets an apostrophe."""
    if isinstance(value, str) and value.startswith(FORMULA_TRIGGERS):
        return "'" + value
    return value


def write_summary_files(batch: BatchResult, folder: str | os.PathLike, *,
                        now: datetime | None = None) -> list[Path]:
    """summary.xlsx, summary.csv and summary.json of ``batch`` in ``folder`` (checked by
    :func:`check_output_folder`); return their paths."""
    folder = Path(folder)
    moment = _moment(now)
    workbook = folder / "summary.xlsx"
    with collector_paused():
        _write_summary(batch, workbook, moment, follow_link=False)
    headers, rows = summary_table(batch)
    buffer = io.StringIO()
    writer = csv.writer(buffer, quoting=csv.QUOTE_NONNUMERIC, lineterminator="\r\n")
    writer.writerow(headers)
    for row in rows:
        writer.writerow(["" if v is None else csv_text(v) for v in row])
    text_path = folder / "summary.csv"
    write_in_folder(text_path, buffer.getvalue().encode("utf-8-sig"))
    document = batch.to_dict()
    for item in document["files"]:  # the folder's own files, relative: the folder may move
        for key in ("json", "output"):
            if item.get(key):
                item[key] = Path(item[key]).name
    document["batch"]["folder"] = None
    document["written"] = moment.isoformat()
    document["table"] = {"columns": list(headers), "rows": rows}
    json_path = folder / "summary.json"
    write_in_folder(json_path, json.dumps(document, indent=1, allow_nan=False).encode("utf-8"))
    written = [workbook, text_path, json_path]
    # last: the manifest names this run and every file it wrote (tolalloc.manifest)
    inputs = [{"name": e.name, "status": e.status,
               "files": [] if e.status == OUTPUT_ERROR else
               [e.data[k] for k in ("json", "output") if e.data.get(k)]} for e in batch.entries]
    run = {"command": "batch", "seed": batch.seed, "base": document["batch"]["base"],
           "options": batch.options, "skipped": document["skipped"]}
    write_manifest(folder, run, inputs, [p.name for p in written], now=moment.astimezone())
    return written


def _write_summary(batch: BatchResult, path: Path, moment: datetime,
                   follow_link: bool = True) -> None:
    """The summary workbook; ``follow_link``: False in the output folder (write_in_folder)."""
    workbook = Workbook()
    workbook.remove(workbook.active)
    book = Book()
    failed = sum(not e.ok for e in batch.entries)
    base = f" on the base design {batch.base.path.name}" if batch.base else ""
    provenance = (f"{len(batch.entries)} inputs{base} ({failed} failed, {len(batch.skipped)} "
                  f"files skipped) run by tolalloc {__version__}; written "
                  f"{moment:%Y-%m-%d %H:%M:%S}. Every number is from the input's own "
                  "document (its STEM.json in the output folder).")
    _consolidated_sheet(book, workbook.create_sheet(CONSOLIDATED_SHEET), batch, provenance)
    _histogram_sheet(book, workbook.create_sheet(HISTOGRAM_SHEET), batch, provenance)
    _cpk_sheet(book, workbook.create_sheet(CPK_SHEET), batch, provenance)
    _capability_sheet(book, workbook.create_sheet(CAPABILITY_SHEET), batch, provenance)
    _sources_sheet(book, workbook.create_sheet(SOURCES_SHEET), batch, provenance)
    _problems_sheet(book, workbook.create_sheet(PROBLEMS_SHEET), batch, provenance)
    workbook.active = 0
    try:
        save_workbook(workbook, path, cached_values=book.cached, recalc_on_load=True,
                      follow_link=follow_link)
    finally:
        release(workbook)


def _consolidated_sheet(book: Book, ws: Worksheet, batch: BatchResult, provenance: str) -> None:
    headers, rows = summary_table(batch)
    _table(book, ws, "consolidated", 1, CONSOLIDATED, rows)
    column = {h: i + 1 for i, h in enumerate(headers)}
    ranked = batch.ranked()
    for index, entry in enumerate(ranked):
        r = HEADER_ROW + 1 + index
        for name in ("First problem", "Verdict reason"):
            book.style(ws.cell(row=r, column=column[name]), alignment=WRAPPED)
        if not entry.ok:
            book.style(ws.cell(row=r, column=column["Status"]), fill=LIMIT_FILL, font=LIMIT_FONT)
        if entry.data.get("below_cpk_target"):
            book.style(ws.cell(row=r, column=column["Rows below Cpk target"]), fill=LIMIT_FILL,
                       font=LIMIT_FONT)
    with_yield = [e for e in ranked if e.yield_ is not None]
    if with_yield and len(batch.entries) > 1:
        book.style(ws.cell(row=HEADER_ROW + 1, column=column["Yield"]), fill=TOP_FILL)
    chart_rows = 0
    if with_yield:
        measured = any((e.data.get("as_measured") or {}).get("yield") is not None
                       for e in with_yield)
        labels = [e.supplier for e in with_yield]
        label = ("Supplier" if all(labels) and len(set(labels)) == len(labels) else "File")
        ws.add_chart(_yield_chart(ws, len(with_yield), label, measured),
                     f"A{HEADER_ROW + len(rows) + 3}")
        chart_rows = 24
    # printed: the comparison columns (File .. Rows below Cpk target) and the chart; the
    # provenance columns right of them are for the screen and for tools
    last = get_column_letter(column["Rows below Cpk target"])
    ws.print_area = f"A1:{last}{HEADER_ROW + len(rows) + 2 + chart_rows}"
    ok = sum(e.ok for e in batch.entries)
    skipped = (f" {len(batch.skipped)} files were not inputs (tolalloc outputs, duplicates; "
               "listed on the Problems sheet)." if batch.skipped else "")
    heading(ws, "Batch summary",
            f"One row per input, worst Monte Carlo yield first (inputs without a yield last): "
            f"{ok} of {len(batch.entries)} ran without problems.{skipped} The yield is the share "
            "inside the window [Lower limit, Upper limit] of the bands in Yield bands, with its "
            "95 % interval; as measured: the measured rows drawn from their fits, the interval "
            "with the fits' sampling uncertainty. Worst case, RSS and nominal are of the "
            "input's bands, mean and sigma of its Monte Carlo. Top contributors by their share "
            "of the output variance (the worst-case span for a worst-case criterion), with who "
            "makes them. Orange: the lowest yield; red: an input that failed (its problems are "
            "on the Problems sheet) or has rows below the Cpk target.",
            "Values in each row's Unit. " + provenance, span=14)


def _yield_chart(ws: Worksheet, count: int, label: str, measured: bool) -> BarChart:
    """Bars of the yield per input (and as measured), markers at the 95 % intervals' ends."""
    last = HEADER_ROW + count
    column = {h: CONSOLIDATED_COLUMNS.index(h) + 1 for h in CONSOLIDATED_COLUMNS}
    categories = Reference(ws, min_col=column[label], min_row=HEADER_ROW + 1, max_row=last)
    bar = BarChart()
    bar.type = "col"
    bar.title = "Monte Carlo yield per input, with its 95 % interval"
    names = ["Yield"] + (["As-measured yield"] if measured else [])
    for name, colour in zip(names, ("70AD47", "5B9BD5")):
        bar.add_data(Reference(ws, min_col=column[name], min_row=HEADER_ROW, max_row=last),
                     titles_from_data=True)
        bar.series[-1].graphicalProperties.solidFill = colour
    bar.set_categories(categories)
    bar.y_axis.title = "Yield"
    bar.y_axis.number_format = "0.0%"
    bar.y_axis.scaling.max = 1
    interval = LineChart()
    ends = ["Yield 95 % low", "Yield 95 % high"] + (
        ["As-measured 95 % low", "As-measured 95 % high"] if measured else [])
    for name in ends:
        interval.add_data(Reference(ws, min_col=column[name], min_row=HEADER_ROW, max_row=last),
                          titles_from_data=True)
    interval.set_categories(categories)
    for series, colour in zip(interval.series, ("C00000", "1F4E79", "C00000", "1F4E79")):
        series.graphicalProperties.line.noFill = True
        series.marker.symbol = "dash"
        series.marker.size = 12
        series.marker.graphicalProperties.solidFill = colour
        series.marker.graphicalProperties.line.solidFill = colour
    bar += interval
    bar.x_axis.title = label
    finish_chart(bar, 22.0, 11.0)
    return bar


def _histogram_sheet(book: Book, ws: Worksheet, batch: BatchResult, provenance: str) -> None:
    """Each input's Monte Carlo histogram as its document gives it, with a density column,
    and one chart per output unit overlaying the inputs (density puts bins of different
    widths on one scale: Freedman, Pisani and Purves, *Statistics*, 4th ed., ch. 3, the area
    of a bar is its share of the samples). Bin centre and density are live formulas carrying
    the value of their own expression."""
    letter = {h: get_column_letter(i + 1) for i, h in enumerate(HISTOGRAM_COLUMNS)}
    rows, spans = [], []
    for entry in batch.ranked():
        mc = entry.monte_carlo
        histogram = mc.get("histogram") or {}
        edges, counts = histogram.get("edges"), histogram.get("counts")
        if not edges or not counts or not mc.get("samples"):
            continue
        first = HEADER_ROW + 1 + len(rows)
        for index, count in enumerate(counts):
            r = first + index
            low, high = edges[index], edges[index + 1]
            centre = Formula(f"=({letter['Bin lower']}{r}+{letter['Bin upper']}{r})/2",
                             (low + high) / 2)
            density = Formula(f"={letter['Count']}{r}/({letter['Samples']}{r}*"
                              f"({letter['Bin upper']}{r}-{letter['Bin lower']}{r}))",
                              count / (mc["samples"] * (high - low)) if high > low else 0.0)
            rows.append([entry.name, entry.data.get("unit"), low, high, count, mc["samples"],
                         centre, density])
        spans.append((entry, first, first + len(counts) - 1))
    _table(book, ws, "histogram", 1, HISTOGRAM_TABLE, rows)
    top = HEADER_ROW + 2
    units = list(dict.fromkeys(entry.data.get("unit") for entry, _, _ in spans))
    for unit in units:
        chart = _histogram_chart(ws, [s for s in spans if s[0].data.get("unit") == unit], unit)
        ws.add_chart(chart, f"{get_column_letter(len(HISTOGRAM_TABLE) + 2)}{top}")
        top += 24
    heading(ws, "Histograms",
            "Each input's Monte Carlo output as its document gives it (its own 50 bins over "
            "its own sample range, the bands of its yield); density = count / (samples x bin "
            "width) puts bins of different widths on one scale, so one chart per output unit "
            "overlays the inputs." if rows else
            "No input has a Monte Carlo histogram (failed inputs, or yield_method exact).",
            "Values in each row's Output unit; density in 1 per unit. " + provenance, span=8)


def _histogram_chart(ws: Worksheet, spans, unit: str) -> ScatterChart:
    """Density against bin centre, one line per input (inputs of one output unit)."""
    x_column = HISTOGRAM_COLUMNS.index("Bin centre") + 1
    y_column = HISTOGRAM_COLUMNS.index("Density") + 1
    chart = ScatterChart()
    windows = {tuple((entry.data.get("limits") or {}).values()) for entry, _, _ in spans}
    window = (" in the window [{:g}, {:g}]".format(*windows.pop())
              if len(windows) == 1 and None not in next(iter(windows)) else "")
    chart.title = f"Monte Carlo output per input [{unit}]{window}"
    for index, (entry, first, last) in enumerate(spans):
        series = Series(Reference(ws, min_col=y_column, min_row=first, max_row=last),
                        Reference(ws, min_col=x_column, min_row=first, max_row=last))
        series.tx = SeriesLabel(v=entry.name)
        series.marker.symbol = "none"
        series.smooth = False
        series.graphicalProperties.line.width = 22000  # EMU, about 1.7 pt
        series.graphicalProperties.line.solidFill = LINE_COLOURS[index % len(LINE_COLOURS)]
        chart.series.append(series)
    chart.x_axis.title = f"Output [{unit}]"
    chart.y_axis.title = f"Density [1/{unit}]"
    chart.x_axis.number_format = "0.00"
    chart.y_axis.number_format = "0.00"
    chart.y_axis.crosses = "min"  # the density axis at the left edge, not at output 0
    chart.x_axis.crosses = "min"
    finish_chart(chart, 18.0, 11.0)
    return chart


def _cpk_sheet(book: Book, ws: Worksheet, batch: BatchResult, provenance: str) -> None:
    rows = []
    for entry in batch.ranked():
        for r in entry.data.get("below_cpk_target") or []:
            interval = _pair(r.get("cpk_ci95"))
            rows.append([entry.name, r.get("id"), r.get("supplier"), r.get("n"), r.get("cpk"),
                         interval[0], interval[1], r.get("ppk"), r.get("cpk_target"),
                         r.get("distribution"), r.get("warning") or None])
    _table(book, ws, "cpk", 1, CPK_TABLE, rows)
    for r in range(HEADER_ROW + 1, HEADER_ROW + 1 + len(rows)):
        book.style(ws.cell(row=r, column=len(CPK_TABLE)), alignment=WRAPPED)
    heading(ws, "Rows below the Cpk target",
            (f"Every measured row whose Cpk is not shown to reach the target {batch.cpk_target:g}"
             ": the lower end of its 95 % interval (Bissell) is under it. Made by: the supplier "
             "whose parts were measured; they must improve (or measure more parts, which "
             "narrows the interval).") if rows else
            f"No measured row is below the Cpk target {batch.cpk_target:g}"
            + ("." if any(e.data.get("measured") for e in batch.entries) else
               " (no input has measured parts)."), provenance, span=8)


def _capability_sheet(book: Book, ws: Worksheet, batch: BatchResult, provenance: str) -> None:
    rows = []
    for entry in batch.ranked():
        for r in entry.data.get("measured") or []:
            cp, cpk, ppk = _pair(r.get("cp_ci95")), _pair(r.get("cpk_ci95")), _pair(
                r.get("ppk_ci95"))
            rows.append([entry.name, r.get("id"), r.get("supplier"), r.get("n"), r.get("mean"),
                         r.get("std"), r.get("cp"), cp[0], cp[1], r.get("cpk"), cpk[0], cpk[1],
                         r.get("pp"), r.get("ppk"), ppk[0], ppk[1], r.get("normality"),
                         r.get("anderson_darling_statistic"), r.get("anderson_darling_p"),
                         r.get("distribution"),
                         "yes" if r.get("below_cpk_target") else "no", r.get("warning") or None])
    _table(book, ws, "capability", 1, CAPABILITY_TABLE, rows)
    heading(ws, "Capability of the measured rows",
            "Per measured row: parts n, mean and standard deviation of the deviations [mm], "
            "the within indices Cp and Cpk (moving range) and the overall Pp and Ppk, with "
            "their 95 % intervals (chi-square; Bissell 1990), the Anderson-Darling normality "
            "test and the distribution the as-measured Monte Carlo draws. Fewer than 30 parts: "
            "the warning says so." if rows else "No input has measured parts.",
            provenance, span=10)


def _build_rows(entry: BatchEntry, folder: Path | None) -> list[dict]:
    """The row sources of a build: from its document in memory, else from the JSON it wrote
    (read one at a time: the batch does not keep them)."""
    document = entry.document
    if document is None and folder is not None and entry.data.get("json"):
        try:
            document = json.loads(read_regular(folder / entry.data["json"]).decode("utf-8"))
        except (OSError, InputError, ValueError):
            document = None
    return list(((document or {}).get("build") or {}).get("rows") or [])


def _sources_sheet(book: Book, ws: Worksheet, batch: BatchResult, provenance: str) -> None:
    rows = []
    for entry in batch.entries:
        if entry.kind == WORKBOOK or not entry.ok:
            continue
        for s in _build_rows(entry, batch.folder):
            rows.append([entry.name, s.get("id"), s.get("from"), s.get("cell"), s.get("how"),
                         s.get("supplier") or None])
    _table(book, ws, "sources", 1, SOURCE_TABLE, rows)
    builds = [e for e in batch.entries if e.kind != WORKBOOK]
    heading(ws, "Row sources",
            "Where every row of every build comes from: the supplier file and the cell of its "
            "ID there (matched by ID, alias or balloon), or 'base' for a row no supplier gives, "
            "which keeps the base design's band." if builds else
            "Whole workbooks: every row comes from its own workbook (no --base).",
            provenance, span=5)


def _problems_sheet(book: Book, ws: Worksheet, batch: BatchResult, provenance: str) -> None:
    rows = [[entry.name, entry.status, problem, str(entry.path)]
            for entry in batch.entries if not entry.ok for problem in entry.problems]
    rows += [[s.path.name, "skipped", s.reason, str(s.path)] for s in batch.skipped]
    _table(book, ws, "problems", 1, PROBLEMS, rows)
    for r in range(HEADER_ROW + 1, HEADER_ROW + 1 + len(rows)):
        book.style(ws.cell(row=r, column=3), alignment=WRAPPED)
    failed = sum(not e.ok for e in batch.entries)
    heading(ws, "Problems",
            (f"Every problem of the {failed} failed input{'s' if failed != 1 else ''}, one per "
             "row, as tolalloc check / run reports it (fix them in the named file and run the "
             "batch again), and the files that were not inputs (status skipped) with why.")
            if rows else "No input failed and no file was skipped.", provenance, span=3)


# ---------------------------------------------------------------------------------------------
# for people
# ---------------------------------------------------------------------------------------------

def summary(batch: BatchResult) -> str:
    """A few lines for a person: one per input (worst yield first), the skipped files, totals."""
    lines = []
    for entry in batch.ranked():
        text = f"{entry.name}: {entry.status}"
        if entry.supplier:
            text += f" ({entry.supplier})"
        verdict = (entry.data.get("verdict") or {}).get("status")
        if verdict:
            text += f", {verdict.upper()}"
        mc = entry.monte_carlo
        if mc.get("yield") is not None:
            low, high = mc["yield_ci95"]
            text += (f", yield {percent(mc['yield'])} (95 % CI {percent(low)} .. "
                     f"{percent(high)})")
        measured = entry.data.get("as_measured") or {}
        if measured.get("yield") is not None:
            low, high = measured["yield_ci95"]
            step = (measured.get("bootstrap") or {}).get("shown_step")
            text += (f", as measured {percent(measured['yield'])} ({percent_to(low, step)} .. "
                     f"{percent_to(high, step)})")
        if entry.seed is not None:
            text += f", seed {entry.seed}"
        lines.append(text)
        for row in entry.data.get("below_cpk_target") or []:
            low = _pair(row.get("cpk_ci95"))[0]
            lines.append(f"  Cpk below target: {row['id']} made by {row.get('supplier')}: Cpk "
                         f"{row.get('cpk'):.3g}, 95 % lower bound {low:.3g} < "
                         f"{row.get('cpk_target'):g}")
        lines.extend(f"  {problem}" for problem in entry.problems)
    for skipped in batch.skipped:
        lines.append(f"skipped {skipped.path}: {skipped.reason}")
    ok = sum(e.ok for e in batch.entries)
    lowest = batch.lowest_yield
    lines.append(f"{ok} of {len(batch.entries)} inputs ok"
                 + (f"; lowest yield {percent(lowest.yield_)} in {lowest.name}"
                    if lowest is not None else ""))
    return "\n".join(lines)
