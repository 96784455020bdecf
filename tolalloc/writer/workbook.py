"""The results workbook: :func:`write_results` loads a copy of the input, replaces an earlier
run's result sheets, annotates the Contributors sheet, writes the result sheets and saves
(a copy, or the input itself in place with a backup)."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

from openpyxl.packaging.custom import StringProperty
from openpyxl.worksheet.worksheet import Worksheet

from .. import report
from ..errors import OutputError
from ..iotools import file_sha256
from ..results import OutputsRunResult, RunResult
from ..schema import CONTRIBUTORS_SHEET, OUTPUT_SHEET, RARE_YIELD_SHEET, SOBOL_SHEET, normalise
from ..sheets import Book, TableLocation, release
from ..workers import collector_paused
from ..xlsxio import (CellKey, check_output_path, default_output_path, load_for_update,
                      replace_in_place, save_workbook)
from .common import allocation_ran, simulated_bands
from .contributors import annotate_contributors
from .outputs import outputs_allocation_sheet, outputs_summary_sheet
from .rare_sheets import rare_yield_sheet, sobol_sheet
from .result_sheets import allocation_sheet, profile_sheet, sensitivity_sheet, yield_sheet
from .summary import summary_sheet

# --- names (candidates for tolalloc.schema) ------------------------------------------------
SUMMARY_SHEET = "Summary"
ALLOCATION_SHEET = "Allocation"
YIELD_SHEET = "Yield"
SENSITIVITY_SHEET = "Sensitivity"
PROFILE_SHEET = "Profile"
RESULT_SHEETS = (SUMMARY_SHEET, ALLOCATION_SHEET, YIELD_SHEET, SENSITIVITY_SHEET, RARE_YIELD_SHEET,
                 SOBOL_SHEET, PROFILE_SHEET)
#: custom document property listing the result sheets tolalloc wrote (JSON list)
RESULT_SHEETS_PROPERTY = "tolalloc.result_sheets"


@dataclass(frozen=True)
class WriteReport:
    """What :func:`write_results` wrote.

    path : the workbook written
    losses : what openpyxl dropped or altered from the input (:func:`tolalloc.xlsxio.detect_losses`)
    notes : every note written to the Summary sheet (losses, warnings, explanations)
    backup : the backup of the input (in-place mode), else None
    sheets : the result sheets written, in order
    output_columns : Contributors output headers written, with their column letters
    tables : every table of the result sheets
    live : quantity -> (sheet, cell) of the live stack formulas
    cached : (sheet, cell) -> cached value of every formula tolalloc wrote
    """

    path: Path
    losses: list[str]
    notes: list[str]
    backup: Path | None = None
    sheets: tuple[str, ...] = ()
    output_columns: dict[str, str] = field(default_factory=dict)
    tables: tuple[TableLocation, ...] = ()
    live: dict[str, CellKey] = field(default_factory=dict)
    cached: dict[CellKey, object] = field(default_factory=dict)

    def table(self, sheet: str, name: str) -> TableLocation:
        """The table called ``name`` on ``sheet`` (KeyError if there is none)."""
        for table in self.tables:
            if table.sheet == sheet and table.name == name:
                return table
        raise KeyError(f"no table {name!r} on sheet {sheet!r}")


def write_results(result: RunResult, output: Path | None = None, *, in_place: bool = False,
                  overwrite: bool = False, now: datetime | None = None,
                  document: dict | None = None) -> WriteReport:
    """Write the results of ``result`` into a copy of its input workbook; return what was written.

    Parameters
    ----------
    result : the run; its input is ``result.project.path``
    output : target workbook (default :func:`tolalloc.xlsxio.default_output_path`,
        ``IN.results.xlsx``); must be None or the input with ``in_place``
    in_place : update the input itself (temporary file, atomic replace, numbered backup)
    overwrite : replace an existing file that tolalloc did not write (``--force``)
    now : the time recorded on the Summary (default: now, local time)
    document : the result document (default :func:`tolalloc.report.to_dict` of ``result``);
        its optional parts "allocation", "monte_carlo", "exact", "stagger", "stagger_design",
        "profile" add sheets and Summary rows

    Raises
    ------
    OutputError  if the workbook has no input path or the output may not be written
    WorkbookError  if the input cannot be read
    """
    source, target, moment = _target(result.project, output, in_place, overwrite, now)
    document = report.to_dict(result) if document is None else document
    with collector_paused():
        loaded = _load(result.project, source, target)
        try:
            return _write(loaded, result, source, target, document, moment, in_place, overwrite)
        finally:
            release(loaded.workbook)


def write_outputs_results(result: OutputsRunResult, output: Path | None = None, *,
                          in_place: bool = False, overwrite: bool = False,
                          now: datetime | None = None,
                          document: dict | None = None) -> WriteReport:
    """Write the results of a run with several outputs into a copy of its input workbook:
    the roll-up and joint yield on the Summary and, where the joint allocation ran, its bands
    on the Allocation sheet (tolalloc.writer.outputs); then output N's own run (N its row on
    the Outputs sheet) on the sheets ``Output N Summary``, ``Output N Allocation``, ... as the
    results workbook of that output alone (:func:`write_results`) has them. Paths, in-place
    mode, replacing an earlier run's sheets and the errors are those of
    :func:`write_results`; ``document`` is :func:`tolalloc.report.outputs_to_dict` of
    ``result`` by default."""
    source, target, moment = _target(result.project, output, in_place, overwrite, now)
    document = report.outputs_to_dict(result) if document is None else document
    with collector_paused():
        loaded = _load(result.project, source, target)
        try:
            book = Book()
            losses, notes = _replace_earlier(loaded, document, in_place, overwrite)
            names = _sheet_names(loaded.workbook, document)
            provenance = _provenance(source, document, moment)
            summary = loaded.workbook.create_sheet(names[SUMMARY_SHEET])
            written = [summary.title]
            if document["outputs"].get("allocation") is not None:
                sheet = loaded.workbook.create_sheet(names[ALLOCATION_SHEET])
                outputs_allocation_sheet(book, sheet, document, provenance)
                written.append(sheet.title)
            runs = document["outputs"]["runs"]
            own = [_output_sheet_names(loaded.workbook, number)
                   for number in range(1, len(runs) + 1)]
            for (name, single), entry, titles in zip(result.outputs, runs, own):
                if entry["name"] != name:
                    raise OutputError(f"The document's output {entry['name']!r} is not the "
                                      f"run's {name!r}; write the run's own document.")
                sheet = loaded.workbook.create_sheet(titles[SUMMARY_SHEET])
                written.append(sheet.title)
                written += _result_sheets(book, loaded.workbook, single, entry["document"],
                                          titles, provenance)
                summary_sheet(book, sheet, single, entry["document"], source, moment,
                              _document_notes(entry["document"]), provenance,
                              live=allocation_ran(entry["document"]) is None)
            notes.append(_rewritten_note(written, contributors=False))
            outputs_summary_sheet(book, summary, document, provenance, notes)
            backup = _save(loaded, book, summary, written, source, target, in_place)
            return WriteReport(target, losses, notes, backup, tuple(written), {},
                               tuple(book.tables), dict(book.live), dict(book.cached))
        finally:
            release(loaded.workbook)


def _target(project, output, in_place: bool, overwrite: bool,
            now: datetime | None) -> tuple[Path, Path, datetime]:
    """The input, the checked output path and the time recorded (local wall-clock)."""
    source = project.path
    if source is None:
        raise OutputError("The run has no input workbook (result.project.path is None); "
                          "results are written into a copy of the input, so read the project "
                          "from a workbook first.")
    source = Path(source)
    if in_place:
        target = Path(output) if output is not None else source
    else:
        target = Path(output) if output is not None else default_output_path(source)
    target = check_output_path(target, input_path=source, overwrite=overwrite, in_place=in_place)
    moment = (now or datetime.now()).replace(microsecond=0)
    if moment.tzinfo is not None:  # spreadsheets store local wall-clock times
        moment = moment.astimezone().replace(tzinfo=None)
    return source, target, moment


def _load(project, source: Path, target: Path):
    if project.input_sha256 is not None and file_sha256(source) != project.input_sha256:
        raise OutputError(f"'{source}' changed after tolalloc read it (saved again while the run "
                          "was going on?); the results would not match it: run tolalloc again.")
    return load_for_update(source, output_path=target,
                           known=(project.cached_values, project.parsed_sheets))


def _replace_earlier(loaded, document: dict, in_place: bool,
                     overwrite: bool) -> tuple[list[str], list[str]]:
    """Remove an earlier run's result sheets; the losses of the input and the notes (losses,
    the document's errors and warnings)."""
    previous = _previous_result_sheets(loaded.workbook)
    # what openpyxl would alter on the result sheets of an earlier run does not matter: they
    # are replaced (the findings of tolalloc.xlsxio.detect_losses name their sheet first)
    replaced = tuple(f"Sheet '{title}': " for title in previous)
    losses = [m for m in loaded.losses if not m.startswith(replaced)]
    if in_place and losses and not overwrite:  # the user's own file would lose them
        raise OutputError("--in-place would drop or alter parts of the workbook itself: "
                          + " ".join(losses) + " Write a copy with -o instead, or pass --force "
                          "to accept (a backup is kept).")
    notes = losses + _document_notes(document)
    for title in previous:
        loaded.workbook.remove(loaded.workbook[title])
    return losses, notes


def _document_notes(document: dict) -> list[str]:
    """The document's errors and warnings as the Summary's notes say them."""
    return ([f"Error: {e}" for e in document.get("errors", [])]
            + [f"Warning: {w}" for w in document.get("warnings", [])])


def _provenance(source: Path, document: dict, moment: datetime) -> str:
    return (f"Input {source.name}; tolalloc {document['tool']['version']}; "
            f"written {moment:%Y-%m-%d %H:%M:%S}.")


def _rewritten_note(written: list[str], contributors: bool = True) -> str:
    columns = "the green Contributors columns and " if contributors else ""
    return (f"Results replace those of an earlier run: {columns}the sheets "
            + ", ".join(written) + " are rewritten by every run; do not type into them.")


def _save(loaded, book: Book, summary: Worksheet, written: list[str], source: Path,
          target: Path, in_place: bool) -> Path | None:
    """Record the result sheets, open on the Summary, save; the backup in place mode."""
    _record_result_sheets(loaded.workbook, written)
    for ws in loaded.workbook.worksheets:  # open on the Summary, one tab selected
        ws.sheet_view.tabSelected = False
    loaded.workbook.active = loaded.workbook.sheetnames.index(summary.title)
    summary.sheet_view.tabSelected = True
    cached = dict(loaded.carried_cached_values())
    cached.update(book.cached)
    if in_place:
        return replace_in_place(source, lambda path: save_workbook(
            loaded.workbook, path, cached_values=cached, recalc_on_load=True))
    save_workbook(loaded.workbook, target, cached_values=cached, recalc_on_load=True)
    return None


def _write(loaded, result: RunResult, source: Path, target: Path, document: dict,
           moment: datetime, in_place: bool, overwrite: bool) -> WriteReport:
    book = Book()
    losses, notes = _replace_earlier(loaded, document, in_place, overwrite)
    names = _sheet_names(loaded.workbook, document)

    table = result.project.table  # where the reader found the table (a supplier's layout too)
    contributors_sheet = _find_sheet(loaded.workbook, table.sheet if table else CONTRIBUTORS_SHEET)
    output_columns = (annotate_contributors(book, contributors_sheet, result, document,
                                            table.header_row if table else 1,
                                            table.columns.get("id") if table else None)
                      if contributors_sheet is not None else {})
    if contributors_sheet is None:
        notes.append(f"No '{table.sheet if table else CONTRIBUTORS_SHEET}' sheet was found to "
                     "annotate.")

    provenance = _provenance(source, document, moment)
    allocation = allocation_ran(document)
    summary = loaded.workbook.create_sheet(names[SUMMARY_SHEET])
    written = [summary.title] + _result_sheets(book, loaded.workbook, result, document, names,
                                               provenance)
    notes.append(_rewritten_note(written))
    summary_sheet(book, summary, result, document, source, moment, notes, provenance,
                  live=allocation is None)

    backup = _save(loaded, book, summary, written, source, target, in_place)
    return WriteReport(target, losses, notes, backup, tuple(written), output_columns,
                       tuple(book.tables), dict(book.live), dict(book.cached))


def _result_sheets(book: Book, workbook, result: RunResult, document: dict,
                   names: dict[str, str], provenance: str) -> list[str]:
    """The result sheets of one run after its Summary (their ``names``), in order: the
    allocation, the yield, the sensitivity, the rare yield, the Sobol indices, the profile;
    the titles written."""
    written = []

    def sheet(name: str) -> Worksheet:
        ws = workbook.create_sheet(names[name])
        written.append(ws.title)
        return ws

    if allocation_ran(document) is not None:
        allocation_sheet(book, sheet(ALLOCATION_SHEET), result, document, provenance)
    if document.get("monte_carlo") is not None:
        yield_sheet(book, sheet(YIELD_SHEET), document, provenance)
    sensitivity_sheet(book, sheet(SENSITIVITY_SHEET), document, provenance,
                      simulated_bands(result, document))
    for key, name, write in (("rare_yield", RARE_YIELD_SHEET, rare_yield_sheet),
                             ("sensitivity", SOBOL_SHEET, sobol_sheet)):
        if document.get(key) is not None:
            write(book, sheet(name), document, provenance)
    if document.get("profile") is not None:
        profile_sheet(book, sheet(PROFILE_SHEET), document["profile"], provenance)
    return written


# ---------------------------------------------------------------------------------------------
# sheets of an earlier run
# ---------------------------------------------------------------------------------------------

def _find_sheet(workbook, name: str) -> Worksheet | None:
    for ws in workbook.worksheets:
        if normalise(ws.title) == normalise(name):
            return ws
    return None


def _previous_result_sheets(workbook) -> list[str]:
    """Titles of the result sheets an earlier tolalloc run recorded (and that still exist)."""
    for prop in workbook.custom_doc_props:
        if prop.name == RESULT_SHEETS_PROPERTY:
            try:
                titles = json.loads(prop.value)
            except (TypeError, ValueError):
                return []
            return [t for t in titles if isinstance(t, str) and t in workbook.sheetnames]
    return []


def _record_result_sheets(workbook, titles: list[str]) -> None:
    props = workbook.custom_doc_props
    for prop in list(props):
        if prop.name == RESULT_SHEETS_PROPERTY:
            props.props.remove(prop)
    props.append(StringProperty(name=RESULT_SHEETS_PROPERTY, value=json.dumps(titles)))


def _output_sheet_names(workbook, number: int) -> dict[str, str]:
    """The titles of output ``number``'s own result sheets (tolalloc.schema.OUTPUT_SHEET);
    an OutputError where the workbook has a sheet of that title (a report reads them by it)."""
    titles = {name: OUTPUT_SHEET.format(number=number, sheet=name) for name in RESULT_SHEETS}
    taken = {normalise(t): t for t in workbook.sheetnames}
    clash = [taken[normalise(t)] for t in titles.values() if normalise(t) in taken]
    if clash:
        raise OutputError(f"The workbook has a sheet '{clash[0]}': the results of output "
                          f"{number} (its row on the Outputs sheet) are written on the sheets "
                          f"'{titles[SUMMARY_SHEET]}', ... Rename that sheet and run again.")
    return titles


def _sheet_names(workbook, document: dict) -> dict[str, str]:
    """The title of each result sheet; ``'Summary (tolalloc)'`` where the user has a 'Summary'."""
    taken = {normalise(t) for t in workbook.sheetnames}
    return {name: name if normalise(name) not in taken else f"{name} (tolalloc)"
            for name in RESULT_SHEETS}
