"""Read what a report is made from: a run's JSON document, a results workbook, or a batch.

Every source becomes one :class:`Loaded`: ``kind`` ('run' or 'batch'), a ``document`` with the
keys of :func:`tolalloc.report.to_dict` (a run) or :meth:`tolalloc.batch.BatchResult.to_dict`
(a batch; each file entry may carry its run's full ``document``), the files it came from with
their SHA-256, the input's Settings table and the notes on what could not be read.

JSON document: read only when it fits the schema and limits of :mod:`tolalloc.document`
(size, list lengths, histogram bins, text lengths, finite numbers, shares in [0, 1]);
otherwise refused with every problem named by its JSON path. A document of an older
``document_version`` is upgraded (:func:`tolalloc.document.upgrade`), a newer one refused.

Results workbook (:mod:`tolalloc.writer`), read by :func:`tolalloc.iotools.load_book` within
its :class:`~tolalloc.iotools.ReadLimits` (only the cells that exist: a far cell or a lying
``<dimension>`` costs one cell): the tables are found by their header text, not by
their position (a table header is matched with :func:`tolalloc.schema.normalise`, so a unit
in brackets or a moved column does not matter), on the sheets ``Summary``, ``Allocation``,
``Yield``, ``Sensitivity``, ``Profile`` and (when the run asked for them) ``Rare yield`` and
``Sobol``; the cached values of the writer's formulas are the
tool's numbers (the writer stores them). What a workbook does not hold (the verdict before the
writer wrote one, the exact tails, the per-stage worst-case maxima beyond their 4 significant
digits) is absent or said in :attr:`Loaded.notes`, never guessed. The verdict of the design
as submitted is read from a ``Verdict`` section of the Summary (quantities Status, Reason,
Basis, Bands, Yield, Yield target, Verdict yield 95 % low / high, Action, Verdict note;
the yield method from the Yield row's note) when the workbook has one, the
allocated bands' from ``Allocated verdict`` (the same quantities after "Allocated"), their
worst cases from the Summary's workbook and allocated stacks; the workbook bands' own Monte
Carlo from ``Yield as submitted``.

The results workbook of several outputs (tolalloc.writer.outputs): the document of
:func:`tolalloc.report.outputs_to_dict` from the Summary's Roll-up, Joint yield and Joint
verdict tables, the Allocation sheet's joint Bands, Windows and Joint allocation tables and
each output's own sheets (``Output N Summary``, ... read as one run's, N the roll-up's
Number); the worst output's document at the top. What those sheets do not hold is absent and
said in :attr:`Loaded.notes`; one without each output's own sheets is refused.

Batch: the ``tolalloc batch --json`` document, a :class:`tolalloc.batch.BatchResult` (in the
same run; every entry then has its document, or names the JSON it wrote), its summary
workbook (``Consolidated`` sheet; the earlier layout with shares below / above is read too),
or a batch output folder: only the files its manifest names (:mod:`tolalloc.manifest`; a
folder without a complete one is refused as incomplete), ``summary.json`` first; a folder's
``summary.json`` or ``summary.xlsx`` named itself is read as its folder (it names the
folder's per-input files beside it; ``-o SUMMARY.xlsx`` writes none, and a summary sent
alone is read alone). A file entry's own document is taken from the entry (``document``),
from a JSON or results workbook the entry names (``json``, ``output``, ``results``, relative
to the batch document's folder), or from ``STEM.json`` / ``STEM.results.xlsx`` beside the
batch document (in a folder: only those its manifest names). Every file an entry records (``files``: the
base design, the supplier sheets, the measurement files, with the SHA-256 the batch read) is
listed with that hash.

A report hashes only the files it reads itself: the document or workbook it was
given, a results workbook a run document names when it carries tolalloc's marker, the input
workbook whose Settings table it reads. The files a document names are looked for beside a
document read from a file (anywhere only for a document of this process), and the files a
batch recorded are shown with the recorded hash, never hashed again.
"""
from __future__ import annotations

import bisect
import copy
import json
import math
import os
import re
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

from .. import document as layout
from ..document import DOCUMENT_VERSION, LEGACY_ERROR_PREFIX
from ..errors import InputError
from ..files import is_tolalloc_output
from ..iotools import ReadLimits, file_sha256, load_book, read_regular
from ..manifest import MANIFEST, read_manifest
from ..rare import method_of_words
from ..verdict import STATUSES
from ..schema import (OUTPUT_SHEET, RARE_YIELD_SHEET, SOBOL_SHEET, YIELD_METHOD_WORDS,
                      normalise)

SUMMARY, ALLOCATION, YIELD, SENSITIVITY, PROFILE = ("Summary", "Allocation", "Yield",
                                                     "Sensitivity", "Profile")
#: the sheets of one run's results (a workbook of several outputs has them once per output)
RUN_SHEETS = (SUMMARY, ALLOCATION, YIELD, SENSITIVITY, PROFILE, RARE_YIELD_SHEET, SOBOL_SHEET)
CONSOLIDATED = "Consolidated"


@dataclass(frozen=True)
class SourceFile:
    """A file a report describes: ``role`` (input, results workbook, JSON document, ...), its
    ``name`` as recorded, the ``path`` where it was found (None: not available here) and its
    SHA-256 (hex; None when the file is not available)."""

    role: str
    name: str
    path: Path | None = None
    sha256: str | None = None
    note: str = ""  # e.g. hashed when the report was made, not when the run read it


@dataclass
class Loaded:
    """A source read for a report (module docstring)."""

    kind: str
    document: dict
    files: list[SourceFile] = field(default_factory=list)
    settings: list[tuple[str, object, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    written: datetime | None = None
    origin: str = "json"  # 'json', 'workbook' or 'run' (an in-process result)


def _file(role: str, name: str | None, *candidates: Path | None) -> SourceFile | None:
    """``name`` and, where one of ``candidates`` is a regular file, its path; never its
    SHA-256: a report hashes only the files it reads itself (a document naming a system file
    would otherwise get that file's hash printed)."""
    if not name:
        return None
    for candidate in candidates:
        if candidate is not None and Path(candidate).is_file():
            return SourceFile(role, name, Path(candidate))
    return SourceFile(role, name)


def _named_by(document_origin: str, given: str, base: Path) -> list[Path]:
    """Where to look for a file a run document names: anywhere for a document of this
    process, only in the folder of a document read from a file (one from elsewhere names
    paths of its own machine, or of this one's system files)."""
    path = Path(given)
    if document_origin == "run":
        return [path if path.is_absolute() else base / path, base / path.name,
                Path.cwd() / path]
    return [base / path.name]


# ---------------------------------------------------------------------------------------------
# entry point
# ---------------------------------------------------------------------------------------------

def load(source, limits: ReadLimits | None = None) -> Loaded:
    """Read ``source``: a document dict (run or batch), a BatchResult, or a path to a
    ``.json`` document, a ``.xlsx`` results / batch summary workbook or a batch folder.
    ``limits``: the read limits of a workbook named as the source (default ReadLimits()).

    Raises
    ------
    InputError  when the path does not exist or is none of these (the message says which
        sources are accepted)
    """
    if isinstance(source, dict):
        return _from_document(source, base=Path.cwd(), origin="run")
    if hasattr(source, "entries") and hasattr(source, "to_dict"):  # tolalloc.batch.BatchResult
        return _from_batch_result(source)
    path = Path(source)
    if path.is_dir():
        return _from_folder(path)
    if not path.is_file():
        raise InputError(f"'{path}': no such file or folder. Give a results workbook "
                         "(.xlsx), a JSON document (tolalloc run --json / batch --json) or a "
                         "batch output folder.")
    suffix = path.suffix.lower()
    if path.name in ("summary.json", "summary.xlsx") and os.path.lexists(path.parent / MANIFEST):
        return _from_folder(path.parent)  # a batch folder's own summary: checked as the folder
    if suffix in (".json", ".xlsx", ".xlsm"):
        loaded = (_from_json_file(path) if suffix == ".json"
                  else _from_workbook_file(path, limits))
        if path.name in ("summary.json", "summary.xlsx") and _names_outputs(loaded, path.parent):
            return _from_folder(path.parent)  # a batch folder's without its manifest: refused
        return loaded
    raise InputError(f"'{path}': expected a results workbook (.xlsx) or a JSON document "
                     f"(.json), not '{path.suffix or 'no extension'}'.")


def _names_outputs(loaded: Loaded, folder: Path) -> bool:
    """Whether a batch summary names per-input output files that lie beside it: the summary
    of an output folder (``-o SUMMARY.xlsx`` writes none; a summary sent alone has none
    beside it), to be read through the folder's manifest."""
    return loaded.kind == "batch" and any(
        isinstance(item, dict) and isinstance(item.get(key), str)
        and os.path.lexists(folder / Path(item[key]).name)
        for item in loaded.document["files"] for key in ("json", "output"))


def _from_json_file(path: Path) -> Loaded:
    size = path.stat().st_size
    if size > layout.MAX_DOCUMENT_BYTES:
        raise InputError(f"'{path}': {size:,} bytes, more than a JSON document tolalloc reads "
                         f"back ({layout.MAX_DOCUMENT_BYTES:,} bytes; tolalloc's own documents "
                         "are far smaller). Give the document of `tolalloc run --json`.")
    try:
        document = json.loads(read_regular(path).decode("utf-8"))
    except (OSError, InputError, UnicodeDecodeError, ValueError, RecursionError) as error:
        reason = "nested too deeply" if isinstance(error, RecursionError) else error
        raise InputError(f"'{path}': not a readable JSON document ({reason}). Write one with "
                         "`tolalloc run FILE --json > FILE.json`.") from None
    if not isinstance(document, dict):
        raise InputError(f"'{path}': the JSON is not an object; expected the document of "
                         "`tolalloc run --json` or `tolalloc batch --json`.")
    if "error" in document and "files" not in document and "limits" not in document:
        problems = (document["error"] or {}).get("problems") if isinstance(
            document["error"], dict) else None
        said = "; ".join(str(p)[:layout.MAX_TEXT] for p in problems[:layout.MAX_PROBLEMS]) \
            if isinstance(problems, list) else "no problems listed"
        raise InputError(f"'{path}' is the error document of a failed run: {said}. Fix the "
                         "workbook and run again.")
    try:
        loaded = _from_document(document, base=path.parent, origin="json")
    except InputError as error:
        raise InputError(f"'{path}': {error}") from None
    loaded.files.insert(0, SourceFile("JSON document", path.name, path, file_sha256(path)))
    return loaded


def _from_document(document: dict, base: Path, origin: str) -> Loaded:
    batch = "files" in document and isinstance(document["files"], list)
    if not batch and ("limits" not in document or "contributors" not in document):
        raise InputError("The JSON is neither a run document (it has no 'limits' and "
                         "'contributors') nor a batch document ('files'); make it with "
                         "`tolalloc run --json` or `tolalloc batch --json`.")
    document = _checked(document, layout.BatchDocument if batch else layout.RunDocument)
    if batch:
        return _batch(document, base, origin)
    loaded = Loaded("run", document, origin=origin)
    _trace_run(loaded, document, base)
    return loaded


def _checked(document: dict, section) -> dict:
    """``document`` checked against the schema of ``section`` (tolalloc.document) and
    upgraded to this version's layout (a batch's entries' documents too); an InputError that
    lists every problem with its JSON path."""
    try:
        layout.version_of(document)
        problems = layout.problems(document, section)
        if problems:
            raise ValueError("not a tolalloc document as this version writes it: "
                             + "; ".join(problems) + ". Give the document of `tolalloc run "
                             "--json` or `tolalloc batch --json` as written.")
        if section is layout.RunDocument:
            return layout.upgrade(document)
        entries = [dict(item, document=layout.upgrade(item["document"]))
                   if isinstance(item.get("document"), dict) else item
                   for item in document["files"]]
        return dict(layout.upgrade(document), files=entries)
    except ValueError as error:
        raise InputError(str(error)) from None


def _trace_run(loaded: Loaded, document: dict, base: Path) -> None:
    """The run's input and results workbook (hashed only where the report reads them: the
    input's Settings table, the results workbook's marker; module docstring), and the input's
    Settings table."""
    given = document.get("input")
    if isinstance(given, str) and given:
        input_file = _file("input workbook", Path(given).name,
                           *_named_by(loaded.origin, given, base))
        # read as a workbook with a Settings table: then (only then) the report has read the
        # file itself, and its hash may be shown and compared
        settings = (read_settings(input_file.path) if input_file.path is not None
                    and input_file.path.suffix.lower() in (".xlsx", ".xlsm") else [])
        if settings:
            loaded.settings = settings
        own = file_sha256(input_file.path) if settings else None
        recorded = document.get("input_sha256")  # the run's own hash, where it records one
        if isinstance(recorded, str) and recorded:
            note = ("" if own in (None, recorded) else
                    f"the file found at that path now has SHA-256 {own}: it changed after "
                    "the run")
            input_file = SourceFile(input_file.role, input_file.name, input_file.path,
                                    recorded, note or "recorded by the run")
        elif own:
            input_file = SourceFile(input_file.role, input_file.name, input_file.path, own,
                                    "of the file found at that path when the report was made "
                                    "(the run records no hash)")
        loaded.files.append(input_file)
    output = document.get("output")
    if isinstance(output, str) and output:
        found = _file("results workbook", Path(output).name,
                      *_named_by(loaded.origin, output, base))
        if found.path is not None and is_tolalloc_output(found.path):  # read as ours: hashed
            found = SourceFile(found.role, found.name, found.path, file_sha256(found.path))
        loaded.files.append(found)
        if not loaded.settings and found.sha256:
            loaded.settings = read_settings(found.path)


# ---------------------------------------------------------------------------------------------
# workbook tables
# ---------------------------------------------------------------------------------------------

class _Table:
    """One table of a sheet: its raw headers, and rows as dicts keyed by normalised header."""

    def __init__(self, headers: list, rows: list[list]):
        self.headers = [str(h) for h in headers]
        self.keys = [normalise(h) for h in headers]
        # a key twice ('Phi [rad]', 'Phi [deg]'): the first keeps it, each also has its full
        # form with the bracket ('phi_rad', 'phi_deg')
        full = [re.sub(r"[^0-9a-z%]+", "_", h.lower()).strip("_") for h in self.headers]
        self.rows = []
        for row in rows:
            entry = {}
            for key, long, cell in zip(self.keys, full, row):
                entry.setdefault(key, cell)
                entry.setdefault(long, cell)
            self.rows.append(entry)

    def header(self, key: str) -> str | None:
        return next((h for h, k in zip(self.headers, self.keys) if k == key), None)

    def column(self, key: str) -> list:
        return [row.get(key) for row in self.rows]


class _Grid:
    """The cells of one sheet that hold something, for finding tables in: values by row and
    column (sparse, as :class:`tolalloc.iotools.Sheet`), each row's normalised text and runs
    of adjacent cells computed once, so finding every table costs what the sheet holds."""

    def __init__(self, sheet):
        self.rows = {r: {c: cell.value for c, cell in cells.items()
                         if cell.value not in (None, "")} for r, cells in sheet.rows.items()}
        self._index: dict[int, tuple[dict[str, list[int]], dict[int, int]]] = {}

    def index(self, r: int) -> tuple[dict[str, list[int]], dict[int, int]]:
        """Row ``r``'s columns by normalised text, and the column where the run of filled
        cells starting at each column ends (exclusive)."""
        if r not in self._index:
            row = self.rows.get(r, {})
            positions: dict[str, list[int]] = {}
            ends: dict[int, int] = {}
            end = None
            for c in sorted(row, reverse=True):
                end = end if end is not None and c + 1 in row else c + 1
                ends[c] = end
                value = row[c]
                # a header is short; long text is never one (and normalising it costs more)
                if not isinstance(value, str) or len(value) <= _LONGEST_HEADER:
                    positions.setdefault(normalise(value), []).append(c)
            for columns in positions.values():
                columns.reverse()
            self._index[r] = positions, ends
        return self._index[r]

    def values(self, r: int, first: int, width: int) -> list:
        row = self.rows.get(r, {})
        return [row.get(c) for c in range(first, first + width)]


#: characters of the longest text read as a table header
_LONGEST_HEADER = 200


def _grid(book, name: str) -> _Grid | None:
    title = book.find(name, normalise)
    return None if title is None else _Grid(book.sheet(title))


def _find(grid: _Grid | None, first: str, *others: str) -> _Table | None:
    """The table whose header row has a cell ``first`` (normalised) followed, in the cells to
    its right, by every one of ``others``; rows down to the first empty one."""
    if not grid:
        return None
    for r in sorted(grid.rows):
        positions, ends = grid.index(r)
        for c in positions.get(first, ()):
            end = ends[c]
            if not all(_within(positions.get(k, ()), c, end) for k in others):
                continue
            headers = grid.values(r, c, end - c)
            rows = []
            below = r + 1
            while True:
                values = grid.values(below, c, end - c)
                if all(v in (None, "") for v in values):
                    break
                rows.append(values)
                below += 1
            return _Table(headers, rows)
    return None


def _within(columns: list[int], first: int, end: int) -> bool:
    """Whether one of the sorted ``columns`` lies in ``first .. end - 1``."""
    at = bisect.bisect_left(columns, first)
    return at < len(columns) and columns[at] < end


def _number(value) -> float | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        return float(value) if math.isfinite(value) else None
    return None


def read_settings(path: Path, limits: ReadLimits | None = None) -> list[tuple[str, object, str]]:
    """The (key, value, unit) rows of a workbook's Settings sheet ([] when it has none), read
    by :func:`tolalloc.iotools.load_book` (its ``limits``; only the cells that exist)."""
    try:
        with load_book(path, limits) as book:
            table = _find(_grid(book, "Settings"), "key", "value")
    except InputError:  # an unreadable workbook has no settings to show; the hash still says
        return []
    if table is None:
        return []
    return [(str(row["key"]), row.get("value"), str(row.get("unit") or ""))
            for row in table.rows if row.get("key") not in (None, "")]


def _from_workbook_file(path: Path, limits: ReadLimits | None = None) -> Loaded:
    try:
        with load_book(path, limits) as book:  # the checked reader: limits, existing cells
            grids = {name: _grid(book, name) for name in
                     (*RUN_SHEETS, CONSOLIDATED, "Settings")}
            summary = _find(grids[SUMMARY], "section", "quantity", "value")
            rollup = (_find(grids[SUMMARY], "output", "lower_limit", "upper_limit")
                      if summary is None else None)
            # the results of several outputs: each output's own run on its own sheets
            own = {number: {name: _grid(book, OUTPUT_SHEET.format(number=number, sheet=name))
                            for name in RUN_SHEETS}
                   for number in _output_numbers(rollup)}
    except InputError as error:
        problems = getattr(error, "problems", None) or [str(error)]
        raise InputError([f"'{path}': not a readable results workbook: {problem}"
                          for problem in problems]) from None
    if grids[SUMMARY] is None and grids[CONSOLIDATED] is not None:
        loaded = _batch(_consolidated(grids[CONSOLIDATED]), path.parent, "workbook")
        loaded.files.insert(0, SourceFile("batch summary workbook", path.name, path,
                                          file_sha256(path)))
        return loaded
    if rollup is not None:
        loaded = Loaded("run", {}, origin="workbook")
        loaded.document = _outputs_document(path, grids, rollup, own, loaded.notes)
        loaded.written = loaded.document.pop("_written", None)
        _workbook_files(loaded, path, grids)
        return loaded
    if summary is None:
        raise InputError(f"'{path}' has no tolalloc results: no 'Summary' sheet with a "
                         "Section / Quantity / Value table (a results workbook is written by "
                         "`tolalloc run`; the input workbook itself has none).")
    loaded = Loaded("run", {}, origin="workbook")
    loaded.document = workbook_document(grids, loaded.notes)
    loaded.written = loaded.document.pop("_written", None)
    _workbook_files(loaded, path, grids)
    return loaded


def _workbook_files(loaded: Loaded, path: Path, grids) -> None:
    """The results workbook (hashed: the report reads it), the input it names and the
    Settings table the results workbook holds (the input's, copied)."""
    loaded.files.append(SourceFile("results workbook", path.name, path, file_sha256(path)))
    given = loaded.document.get("input")
    if given:
        loaded.files.append(_file("input workbook", given, path.parent / given))
    table = _find(grids["Settings"], "key", "value")
    if table is not None:
        loaded.settings = [(str(row["key"]), row.get("value"), str(row.get("unit") or ""))
                           for row in table.rows if row.get("key") not in (None, "")]


# ---------------------------------------------------------------------------------------------
# several outputs (tolalloc.writer.outputs)
# ---------------------------------------------------------------------------------------------

def _output_numbers(rollup: _Table | None) -> list[int]:
    """The roll-up's output numbers (their rows on the Outputs sheet, from 1), in order."""
    if rollup is None:
        return []
    numbers = [_number(row.get("number")) for row in rollup.rows]
    return sorted({int(n) for n in numbers if n is not None and n == int(n) and n >= 1})


def _outputs_document(path: Path, grids, rollup: _Table, own: dict[int, dict],
                      notes: list[str]) -> dict:
    """The run document of several outputs (tolalloc.report.outputs_to_dict) from the
    roll-up, joint yield and joint verdict of the Summary, the joint allocation of the
    Allocation sheet and each output's own sheets (read as one output's results,
    :func:`workbook_document`): the worst output's document with the ``outputs`` section."""
    numbers = {}
    for row in rollup.rows:
        number = _number(row.get("number"))
        if number is None or not own.get(int(number), {}).get(SUMMARY):
            raise InputError(
                f"'{path}' is the results workbook of several outputs (an Outputs sheet) "
                f"without output {row.get('output')!r}'s own sheets ('"
                + OUTPUT_SHEET.format(number="N", sheet=SUMMARY) + "', ...: a tolalloc before "
                "they were written, or they were deleted); its Summary holds the roll-up, "
                "not each output's run. Run it again with this tolalloc, or write the report "
                "with the run: `tolalloc run INPUT.xlsx --report REPORT.html`, or from its "
                "JSON document: `tolalloc run INPUT.xlsx --json > RUN.json`, then `tolalloc "
                "report RUN.json -o REPORT.html`.")
        numbers[str(row["output"])] = int(number)
    runs, written = [], []
    for name, number in sorted(numbers.items(), key=lambda item: item[1]):
        said: list[str] = []
        document = workbook_document(own[number], said)
        written.append(document.pop("_written", None))
        notes.extend(f"Output {name}: {note}" for note in said)
        runs.append({"name": name, "document": document})
    documents = {entry["name"]: entry["document"] for entry in runs}
    rollup_rows = [_rollup_entry(row, documents[str(row["output"])]) for row in rollup.rows]
    outside = {r["name"]: r["joint_failure"] for r in rollup_rows}
    failures = {entry["name"]: outside[entry["name"]] for entry in runs}  # the runs' order
    joint, joint_exact = _joint_yields(grids[SUMMARY], failures)
    worst = rollup_rows[0]["name"]
    document = copy.deepcopy(documents[worst])
    # the Summary's warnings: the worst output's own, then the run's (outputs_to_dict)
    said = [text[len("Warning: "):] for text in _summary_notes(grids[SUMMARY])
            if text.startswith("Warning: ")]
    own_warnings = document["warnings"]
    run_warnings = (said[len(own_warnings):] if said[:len(own_warnings)] == own_warnings
                    else [text for text in said if text not in own_warnings])
    document["warnings"] = own_warnings + run_warnings
    document["_written"] = written[0]
    document["outputs"] = {"rollup": rollup_rows, "joint": joint, "joint_exact": joint_exact,
                           "joint_verdict": _joint_verdict(grids[SUMMARY]),
                           "joint_rare": _joint_rare(grids[SUMMARY]),
                           "allocation": _joint_allocation(grids[ALLOCATION]),
                           "warnings": run_warnings, "runs": runs}
    section = document["outputs"]
    missing = ([] if section["joint_exact"] is None else
               ["the exact joint yield's share outside each output's window"]) + (
        [] if not (section["allocation"] or {}).get("outputs") else
        ["the joint allocation's note on an output that cannot be met alone"])
    if missing:
        notes.append("The results workbook of several outputs does not hold "
                     + " nor ".join(missing) + " (the run's JSON document has them).")
    return document


def _status(value) -> str | None:
    """A verdict status from its cell ('n/a' or anything else: None)."""
    text = str(value or "").strip().lower()
    return text if text in STATUSES else None


def _rollup_entry(row: dict, document: dict) -> dict:
    """One roll-up row: the window and verdicts of the Roll-up table, the yield each verdict
    judged from the output's own Summary (tolalloc.verdict.rollup: the verdict's yield)."""
    verdict = document.get("verdict") or {}
    allocated_status = _status(row.get("verdict_allocated"))
    allocated = (document.get("allocated_verdict") or {}) if allocated_status else {}
    unit = row.get("unit")
    return {"name": str(row["output"]), "unit": None if unit in (None, "") else str(unit),
            "lower_limit": _number(row.get("lower_limit")),
            "upper_limit": _number(row.get("upper_limit")),
            "status": _status(row.get("verdict_as_submitted")),
            "yield": verdict.get("yield"), "yield_method": verdict.get("yield_method"),
            "allocated_status": allocated_status,
            "allocated_yield": allocated.get("yield") if allocated_status else None,
            "allocated_yield_method": (allocated.get("yield_method") if allocated_status
                                       else None),
            "joint_failure": _number(row.get("outside_in_the_joint_run")),
            **({"stage": str(row["stage"])} if row.get("stage") not in (None, "") else {})}


def _joint_yields(grid, failures: dict[str, float | None]) -> tuple[dict, dict | None]:
    """The Joint yield table: its Monte Carlo row (each output's share outside its window
    from the roll-up's 'Outside in the joint run') and its exact row, where there is one."""
    table = _find(grid, "joint_yield", "yield", "interval_low", "interval_high")
    rows = table.rows if table is not None else []
    found = []
    for row in rows:
        match = re.search(r"\(([^()]*)\)\s*$", str(row.get("joint_yield") or ""))
        low, high = _number(row.get("interval_low")), _number(row.get("interval_high"))
        samples = _number(row.get("samples"))
        entry = {"method": match.group(1) if match else None,
                 "yield": _number(row.get("yield")),
                 "interval": [low, high] if low is not None and high is not None else None,
                 "worst": row.get("fails_most_often"),
                 "confidence": _number(row.get("confidence"))}
        if samples is not None:  # the exact row has none ('n/a')
            entry["samples"] = int(samples)
        found.append(entry)
    if not found:
        raise InputError("the Summary of several outputs has no Joint yield table (Joint "
                         "yield, Yield, Interval low, Interval high, ...).")
    found[0]["failures"] = failures
    return found[0], (found[1] if len(found) > 1 else None)


def _quantities(table: _Table | None, first: str) -> list[tuple[str, object]]:
    """A two-column table's (quantity, value) rows, the quantity normalised."""
    return [(normalise(r[first]), r.get("value")) for r in (table.rows if table else [])
            if r.get(first) not in (None, "")]


def _absent(value):
    """A cell the writer marks 'n/a' (a number the run did not compute): None."""
    return None if isinstance(value, str) and value.strip().lower() == "n/a" else value


def _joint_verdict(grid) -> dict | None:
    """The Joint verdict table (tolalloc.writer.outputs.joint_verdict_rows)."""
    rows = _quantities(_find(grid, "joint_verdict", "value"), "joint_verdict")
    if not rows:
        return None
    values = dict(rows)
    low, high = _number(values.get("yield_95_%_low")), _number(values.get("yield_95_%_high"))
    return {"status": _status(values.get("status")), "reason": str(values.get("reason") or ""),
            "basis": values.get("decided_by"), "bands": values.get("bands"),
            "yield_target": _number(values.get("yield_target")),
            "actions": [str(v) for k, v in rows if k == "next_step"],
            "notes": [str(v) for k, v in rows if k == "verdict_note"],
            "yield": _number(values.get("yield")),
            "yield_ci95": [low, high] if low is not None and high is not None else None,
            "yield_method": values.get("yield_method") or None}


def _joint_rare(grid) -> dict | None:
    """The Joint failure table (tolalloc.writer.outputs.joint_rare_rows)."""
    table = _find(grid, "joint_failure", "value")
    rows = [(str(r["joint_failure"]), r.get("value")) for r in (table.rows if table else [])
            if r.get("joint_failure") not in (None, "")]
    if not rows:
        return None
    values = {normalise(k): v for k, v in rows}
    low, high = _number(values.get("interval_low")), _number(values.get("interval_high"))
    return {"failure_low": _number(values.get("failure_at_least")),
            "failure_high": _number(values.get("failure_at_most")),
            "interval": [low, high] if low is not None and high is not None else None,
            "confidence": _number(values.get("confidence_at_least")),
            "worst": values.get("largest") or None,
            "rates": {k[len("Rate "):]: _number(v) for k, v in rows if k.startswith("Rate ")}}


def _joint_allocation(grid) -> dict | None:
    """The joint allocation of the Allocation sheet: its quantities, its bands (the new ones
    where it succeeded) and each output's stack on them."""
    rows = _quantities(_find(grid, "joint_allocation", "value"), "joint_allocation")
    if not rows:
        return None
    values = dict(rows)
    allocation = {"method": values.get("method"), "criterion": values.get("criterion"),
                  "status": values.get("status"), "cost": _number(_absent(values.get("cost"))),
                  "message": values.get("message"), "solver": values.get("solver") or None,
                  "attempts": [str(v) for k, v in rows if k == "attempt"], "rows": [],
                  "outputs": []}
    bands = _find(grid, "id", "old_lower", "old_upper", "new_lower", "new_upper")
    for row in bands.rows if bands is not None else []:
        entry = {"id": str(row["id"]), "old_lower": _number(row.get("old_lower")),
                 "old_upper": _number(row.get("old_upper")),
                 "locked": str(row.get("locked") or "").lower() == "yes",
                 "at_limit": row.get("at_limit") or None,
                 "kept": str(row.get("kept") or "").lower() == "yes",
                 "reason": row.get("why_kept") or None}
        if allocation["status"] == "optimal":  # else 'not allocated'
            entry.update(lower=_number(row.get("new_lower")), upper=_number(row.get("new_upper")),
                         width=_number(row.get("new_width")), cost=_number(row.get("cost")))
        allocation["rows"].append(entry)
    windows = _find(grid, "output", "worst_case_min", "worst_case_max", "mean", "sigma")
    for row in windows.rows if windows is not None else []:
        allocation["outputs"].append(
            {"name": str(row["output"]), "binds": str(row.get("binds") or "").lower() == "yes",
             **{key: _number(row.get(key)) for key in ("worst_case_min", "worst_case_max",
                                                       "mean", "sigma", "lower_margin",
                                                       "upper_margin")}})
    return allocation


def _summary_notes(grid) -> list[str]:
    """The texts under the Summary's 'Notes' heading (column A), in order."""
    if grid is None:
        return []
    start = next((r for r in sorted(grid.rows) if grid.rows[r].get(1) == "Notes"), None)
    if start is None:
        return []
    return [str(grid.rows[r][1]) for r in sorted(grid.rows)
            if r > start and isinstance(grid.rows[r].get(1), str)]


def _summary_rows(grid) -> list[dict]:
    table = _find(grid, "section", "quantity", "value")
    return [row for row in table.rows if row.get("quantity") not in (None, "")] if table else []


def workbook_document(grids: dict[str, _Grid | None], notes: list[str]) -> dict:
    """A run document (the keys of tolalloc.report.to_dict that the workbook holds) from the
    result sheets' tables; ``notes`` gets what is missing or approximate."""
    rows = _summary_rows(grids[SUMMARY])
    by_quantity: dict[str, dict] = {}
    for row in rows:
        by_quantity.setdefault(normalise(row["quantity"]), row)

    def value(quantity: str):
        row = by_quantity.get(normalise(quantity))
        return None if row is None else row.get("value")

    def num(quantity: str) -> float | None:
        return _number(value(quantity))

    def section(name: str) -> list[dict]:
        return [row for row in rows if normalise(row.get("section") or "") == normalise(name)]

    document: dict = {}
    tool = str(value("Tool version") or "")
    name, _, version = tool.partition(" ")
    document["tool"] = {"name": name or "tolalloc", "version": version or None}
    written_version = _number(value("Document version"))  # none before version 1
    if written_version is not None and written_version > DOCUMENT_VERSION:
        raise InputError(f"the results workbook has document version {written_version:g} "
                         f"(written by tolalloc {version or 'of a later release'}); this "
                         f"tolalloc reads document versions up to {DOCUMENT_VERSION}. Upgrade "
                         "tolalloc (pip install -U tolalloc) to read it.")
    document["document_version"] = DOCUMENT_VERSION  # read into this version's layout
    document["input"] = value("Input file")
    written = value("Written")
    document["_written"] = written if isinstance(written, datetime) else None
    document["model"] = value("Model")
    unit = next((row.get("unit") for row in rows if normalise(row["quantity"]) == "lower_limit"
                 and row.get("unit")), None)
    document["unit"] = unit
    document["limits"] = {"lower": num("Lower limit"), "upper": num("Upper limit")}
    document["nominal"] = {str(row["quantity"])[len("Nominal "):]: _number(row.get("value"))
                           for row in section("Nominal")}
    document["mean"] = {str(row["quantity"])[len("Mean "):]: _number(row.get("value"))
                        for row in section("Mean")}
    at_mean_inputs = {str(row["quantity"])[len("At mean inputs "):]: _number(row.get("value"))
                      for row in section("At mean inputs")}
    if at_mean_inputs:  # results written before the section existed have only the mean
        document["at_mean_inputs"] = at_mean_inputs
    stages = {}
    maxima = {}
    for row in section("Worst case"):
        label = str(row["quantity"])
        if normalise(label) in ("worst_case_min", "worst_case_max"):
            continue
        stage = label[len("Worst case "):]
        if stage.endswith(" max"):  # its own cell (tolalloc.writer.summary)
            maxima[stage[:-len(" max")]] = _number(row.get("value"))
            continue
        match = re.search(r"to\s+(-?[0-9.eE+-]+)", str(row.get("note") or ""))
        stages[stage] = {"min": _number(row.get("value")),
                         "max": float(match.group(1)) if match else None,
                         "max_text": match.group(1) if match else None}
    for stage, maximum in maxima.items():
        if stage in stages:
            stages[stage].update(max=maximum, max_text=None)
    if any(s["max_text"] is not None for s in stages.values()):
        notes.append("Per-stage worst-case maxima are read from the Summary's notes, where the "
                     "workbook gives them to 4 significant digits (a results workbook of an "
                     "earlier tolalloc).")
    for entry in stages.values():
        if entry["max_text"] is None:
            del entry["max_text"]
    document["worst_case"] = {"min": num("Worst case min"), "max": num("Worst case max"),
                              "stages": stages}
    k = next((float(m.group(1)) for row in section("RSS")
              for m in [re.search(r"([0-9.]+)\s*sigma", str(row["quantity"]))] if m), None)
    document["rss"] = {"mean": num("RSS mean"), "sigma": num("RSS sigma"),
                       "min": next((_number(r.get("value")) for r in section("RSS")
                                    if normalise(r["quantity"]) == "rss_min"), None),
                       "max": next((_number(r.get("value")) for r in section("RSS")
                                    if normalise(r["quantity"]) == "rss_max"), None),
                       "k": k}
    document["modified_rss"] = {"factor": num("Correction factor Cf"),
                                "min": num("Modified RSS min"), "max": num("Modified RSS max")}
    document["statistical"] = {"mean": num("RSS mean"), "sigma": num("RSS sigma"),
                               "cp": num("Cp"), "cpk": num("Cpk"),
                               "predicted_yield": num("Predicted yield"),
                               "dpmo": num("Defects per million")}
    document["seed"] = _number(value("Seed"))
    if document["seed"] is not None:
        document["seed"] = int(document["seed"])
    said = [str(row.get("value") or "") for row in section("Notes")]
    warnings = [text[len("Warning: "):] for text in said if text.startswith("Warning: ")]
    # a workbook of document version 0 wrote a design error as "Warning: ERROR: ..."
    legacy = [text for text in warnings if text.startswith(LEGACY_ERROR_PREFIX)]
    document["errors"] = ([text[len("Error: "):] for text in said if text.startswith("Error: ")]
                          + [text[len(LEGACY_ERROR_PREFIX):] for text in legacy])
    document["warnings"] = [text for text in warnings if text not in legacy]
    document["verdict"] = _verdict(section("Verdict"))
    if document["verdict"] is not None:  # the submitted design's verdict judges these bands
        document["verdict"]["worst_case"] = {k: document["worst_case"][k] for k in ("min", "max")}
    submitted = _submitted_monte_carlo(section("Yield as submitted"))
    if submitted is not None:
        document["submitted_monte_carlo"] = submitted
    if document["verdict"] is None:
        notes.append("The workbook records no verdict (its Summary has no Verdict section); "
                     "make the report from the run's JSON (`tolalloc run --json`) or from a "
                     "workbook written by a tolalloc that records it.")

    contributors, units = _contributors(grids, notes)
    document["contributors"] = contributors
    document["allocation"] = _allocation(grids, value, num, units)
    allocated_verdict = _verdict(section("Allocated verdict"), "allocated_")
    if allocated_verdict is not None:
        document["allocated_verdict"] = allocated_verdict
        achieved = (document["allocation"] or {}).get("achieved") or {}
        if achieved.get("worst_case_min") is not None:
            allocated_verdict["worst_case"] = {"min": achieved["worst_case_min"],
                                               "max": achieved.get("worst_case_max")}
    monte_carlo = _monte_carlo(grids, rows, num)
    if monte_carlo is not None:
        document["monte_carlo"] = monte_carlo
    if num("Exact yield") is not None:
        bands = _bands_of(by_quantity.get("exact_yield"))
        document["exact"] = {"yield": num("Exact yield"), "mean": num("Exact mean"),
                             "std": num("Exact std"), "bands": bands,
                             "linearised": "linearised" in str(
                                 by_quantity["exact_yield"].get("note") or "")}
    design = {key: value(label) for label, key in _STAGGER_DESIGN.items()
              if value(label) is not None}
    if design:
        design["feasible"] = str(design.get("feasible", "")).lower() == "yes"
        document["stagger_design"] = design
    stagger = {key: value(label) for label, key in _STAGGER.items() if value(label) is not None}
    if stagger:
        preload = {k[len("preload_"):]: stagger.pop(k) for k in list(stagger)
                   if k.startswith("preload_")}
        document["stagger"] = dict(stagger, preload=preload)
    profile = _profile(grids)
    if profile is not None:
        document["profile"] = profile
    rare = _rare_yield(grids.get(RARE_YIELD_SHEET), notes)
    if rare is not None:
        document["rare_yield"] = rare
    indices = _sobol(grids.get(SOBOL_SHEET))
    if indices is not None:
        document["sensitivity"] = indices
    return document


def _labelled(table: _Table, column: str) -> dict[str, object]:
    """A Quantity table's ``column`` by its quantity's text as written, lower case (its
    labels differ only in a bracket at times: 'Failure probability [ppm]')."""
    return {str(r["quantity"]).strip().lower(): r.get(column) for r in table.rows
            if r.get("quantity") not in (None, "")}


#: the Rare yield sheet's per-side quantities (tolalloc.writer.rare_sheets) -> document keys
_RARE_SIDE = {"failure probability": "estimate", "failure probability [ppm]": "ppm",
              "samples": "samples", "failing samples": "failures",
              "effective samples": "effective_samples"}
_RARE_POINT = {"form reliability index beta": "beta", "form phi(-beta)": "form",
               "sorm breitung": "breitung", "sorm hohenbichler": "hohenbichler",
               "sorm tvedt": "tvedt"}


def _rare_yield(grid, notes: list[str]) -> dict | None:
    """The document's ``rare_yield`` from the Rare yield sheet: per side its quantities, the
    most probable design point with its values from the design-point table, the window's
    yield, method, bands and how the method was chosen."""
    sides_table = _find(grid, "quantity", "below_the_lower_limit", "above_the_upper_limit")
    if sides_table is None:
        return None
    design = _find(grid, "id", "nominal", "band_lower")
    totals = _find(grid, "quantity", "value", "note")
    whole = _labelled(totals, "value") if totals is not None else {}
    rare: dict = {"method": method_of_words(whole.get("method")),
                  "yield": _number(whole.get("yield")),
                  "interval": [_number(whole.get("yield interval low")),
                               _number(whole.get("yield interval high"))],
                  "bands": whole.get("bands"),
                  "note": str(whole.get("how the method was chosen") or "")}
    for side, column in (("below", "below_the_lower_limit"), ("above", "above_the_upper_limit")):
        cells = _labelled(sides_table, column)
        entry: dict = {key: _number(cells.get(label)) for label, key in _RARE_SIDE.items()}
        for key in ("samples", "failures"):
            entry[key] = int(entry[key]) if entry[key] is not None else None
        entry["method"] = method_of_words(cells.get("method"))
        entry["interval"] = [_number(cells.get("95 % interval low")),
                             _number(cells.get("95 % interval high"))]
        reached = str(cells.get("interval target reached") or "").lower()
        entry["reached"] = {"yes": True, "no": False}.get(reached)
        found = int(_number(cells.get("design points found")) or 0)
        points = []
        if found:
            point = {key: _number(cells.get(label)) for label, key in _RARE_POINT.items()}
            key = f"{side}:_value"
            point["values"] = {str(r["id"]): _number(r.get(key)) for r in
                               (design.rows if design is not None else [])
                               if r.get("id") and _number(r.get(key)) is not None}
            # the sheet gives the most probable design point and how many were found: the
            # others' entries stay empty (their numbers are in the run's JSON document)
            points = [point] + [{} for _ in range(found - 1)]
            if found > 1:
                notes.append(f"The Rare yield sheet gives the most probable of the {side} "
                             f"side's {found} design points; the others are in the run's JSON "
                             "document (`tolalloc run --json`).")
        entry["design_points"] = points
        rare[side] = entry
    likelier = max((rare["below"], rare["above"]), key=lambda e: e.get("estimate") or 0.0)
    rare["ppm_below"], rare["ppm_above"] = rare["below"]["ppm"], rare["above"]["ppm"]
    rare["design_point"] = (dict(likelier["design_points"][0]["values"])
                            if likelier["design_points"] else None)
    return rare


def _sobol(grid) -> dict | None:
    """The document's ``sensitivity`` (the Sobol indices) from the Sobol sheet: the rows as
    ranked there, the first-order sum table, the differences from the linear shares."""
    table = _find(grid, "rank", "id", "first_order", "total")
    if table is None:
        return None

    def column(prefix: str, end: str) -> str | None:
        return next((k for k in table.keys if k.startswith(prefix) and k.endswith(end)), None)

    keys = {"first_low": column("first_order_", "_low"),
            "first_high": column("first_order_", "_high"),
            "total_low": column("total_", "_low"), "total_high": column("total_", "_high")}
    rows = [{"id": str(r["id"]), "first_order": _number(r.get("first_order")),
             "first_order_interval": [_number(r.get(keys["first_low"])),
                                      _number(r.get(keys["first_high"]))],
             "total": _number(r.get("total")),
             "total_interval": [_number(r.get(keys["total_low"])),
                                _number(r.get(keys["total_high"]))],
             "variance_share": _number(r.get("linear_variance_share"))}
            for r in table.rows if r.get("id") not in (None, "")]
    sums = _find(grid, "quantity", "value")
    values = _labelled(sums, "value") if sums is not None else {}

    def labelled(start: str, end: str = ""):
        return next((v for k, v in values.items() if k.startswith(start) and k.endswith(end)),
                    None)

    samples, evaluations = _number(values.get("quasi-random rows n")), _number(
        values.get("model evaluations"))
    differences = _find(grid, "differs_from_the_linear_variance_share")
    return {"method": "sobol", "estimator": values.get("estimator"),
            "design": values.get("design"), "interval": values.get("interval"),
            "confidence": _number(values.get("confidence")),
            "variance": _number(values.get("variance of the output")),
            "samples": int(samples) if samples is not None else None,
            "evaluations": int(evaluations) if evaluations is not None else None,
            "first_order_sum": _number(values.get("first-order sum")),
            "first_order_sum_interval": [_number(labelled("first-order sum ", " low")),
                                         _number(labelled("first-order sum ", " high"))],
            "interactions": _number(labelled("interactions")),
            "rows": rows, "bands": values.get("bands"),
            "differences": [str(v) for v in (differences.column(
                "differs_from_the_linear_variance_share") if differences else []) if v]}


#: Summary quantities of the writer's Stagger design / Stagger sections -> document keys
_STAGGER_DESIGN = {
    "Design feasible": "feasible", "Design stagger angle": "angle",
    "Design target fraction": "fraction", "Design clearance removed": "clearance_removed",
    "Design preload fraction": "preload_fraction", "Design max preload": "max_preload",
    "Design preload quantile": "preload_quantile", "Design preload max": "preload_max",
    "Design over max preload": "over_max_preload", "Design best angle": "best_angle",
    "Design best fraction": "best_fraction", "Design samples": "samples",
    "Design message": "message"}
_STAGGER = {
    "Stagger angle": "angle", "Yield with the stagger": "yield",
    "Preload mean": "preload_mean", "Preload std": "preload_std", "Preload max": "preload_max",
    "Fraction preloaded": "preload_fraction_preloaded",
    "Fraction over max preload": "preload_fraction_over_max_preload"}


def _verdict(rows: list[dict], prefix: str = "") -> dict | None:
    """A verdict from its Summary section; ``prefix`` starts its quantities ('allocated_')."""
    if not rows:
        return None

    def key(row) -> str:
        name = normalise(row["quantity"])
        return name[len(prefix):] if prefix and name.startswith(prefix) else name

    values = {key(r): r.get("value") for r in rows}
    notes = {key(r): r.get("note") for r in rows}
    status = str(values.get("status") or values.get("verdict") or "").strip().lower()
    if not status:
        return None
    target = _number(values.get("yield_target"))
    # the writer puts the reason in the Verdict row's note, the basis on 'Decided by' (its
    # note names the bands) and the verdict's yield on 'Yield'
    reason = values.get("reason") or notes.get("verdict") or ""
    bands = values.get("bands") or _bands_of({"note": str(notes.get("decided_by") or "")
                                               .removeprefix("of the ")})
    # the Yield row's note: '<bands>, <method in words>: yield ...' (tolalloc.writer.summary)
    words = str(notes.get("yield") or "").partition(": ")[0].rpartition(", ")[2]
    method = next((m for m, w in YIELD_METHOD_WORDS.items() if w == words), None)
    low = _number(values.get("verdict_yield_95_%_low"))
    high = _number(values.get("verdict_yield_95_%_high"))
    interval = {} if low is None or high is None else {"yield_ci95": [low, high]}
    return {"status": status, "reason": str(reason),
            "basis": values.get("basis") or values.get("decided_by"), "bands": bands,
            "yield_target": target, "yield": _number(values.get("yield")),
            "yield_method": method,
            "actions": [str(r.get("value")) for r in rows
                        if key(r) in ("action", "next_step", "actions") and r.get("value")],
            "notes": [str(r.get("value")) for r in rows
                      if key(r) == "verdict_note" and r.get("value")], **interval}


def _submitted_monte_carlo(rows: list[dict]) -> dict | None:
    """The Summary's 'Yield as submitted' rows (the writer's 'Submitted ...' quantities)."""
    values = {normalise(r["quantity"]).removeprefix("submitted_"): _number(r.get("value"))
              for r in rows}
    if values.get("monte_carlo_yield") is None:
        return None
    samples = values.get("samples")
    document = {"yield": values["monte_carlo_yield"],
                "yield_ci95": [values.get("yield_95_%_interval_low"),
                               values.get("yield_95_%_interval_high")],
                "samples": int(samples) if samples is not None else None,
                "below_lower": values.get("below_the_lower_limit"),
                "above_upper": values.get("above_the_upper_limit"),
                "mean": values.get("monte_carlo_mean"), "std": values.get("monte_carlo_std"),
                "bands": "workbook"}
    if document["samples"]:
        document["failures"] = round((1.0 - document["yield"]) * document["samples"])
    return document


def _bands_of(row: dict | None) -> str | None:
    """'allocated' or 'workbook' from a Summary note that starts 'allocated bands...'."""
    note = str((row or {}).get("note") or "")
    match = re.match(r"\s*(\w+) bands", note)
    return match.group(1) if match else None


def _contributors(grids, notes: list[str]) -> tuple[list[dict], dict[str, tuple[str, float]]]:
    """The contributor rows from the Sensitivity (Pareto) table, their unit and band from the
    Allocation table or the Summary's band table; ``units``: id -> (row unit, mm per unit)."""
    units: dict[str, tuple[str, float]] = {}
    bands: dict[str, tuple[float | None, float | None]] = {}
    allocation = _find(grids[ALLOCATION], "id", "row_unit")
    band_table = allocation or _find(grids[SUMMARY], "id", "row_unit", "lower", "upper")
    if band_table is not None:
        for row in band_table.rows:
            scale = _number(row.get("mm_per_unit")) or 1.0
            units[str(row["id"])] = (str(row.get("row_unit") or "mm"), scale)
            lower = _number(row.get("old_lower", row.get("lower")))
            upper = _number(row.get("old_upper", row.get("upper")))
            bands[str(row["id"])] = (None if lower is None else lower * scale,
                                     None if upper is None else upper * scale)
    pareto = _find(grids[SENSITIVITY], "rank", "id")
    contributors = []
    if pareto is None:
        notes.append("The workbook has no Sensitivity table; the Pareto is left out.")
        return contributors, units
    for row in pareto.rows:
        ident = row.get("id")
        if ident in (None, ""):
            continue
        ident = str(ident)
        if _number(row.get("rank")) is None:  # an 'others' row of a shortened Pareto
            continue
        unit, _ = units.get(ident, ("mm", 1.0))
        lower, upper = bands.get(ident, (None, None))
        stage = row.get("stage")
        contributors.append({
            "id": ident, "stage": int(stage) if isinstance(stage, (int, float)) else stage,
            "sensitivity": _number(row.get("sensitivity")),
            "sensitivity_source": row.get("source"), "sigma": _number(row.get("sigma")),
            "variance_share": _number(row.get("variance_share")),
            "worst_case_share": _number(row.get("worst_case_share")),
            "input_unit": unit, "lower": lower, "upper": upper})
    return contributors, units


def _allocation(grids, value, num, units) -> dict:
    method = value("Method")
    status = value("Status")
    allocation = {"method": method, "criterion": value("Criterion"),
                  "status": status or "skipped", "cost": num("Cost"),
                  "message": value("Message"), "rows": []}
    table = _find(grids[ALLOCATION], "id", "row_unit")
    if table is not None:
        optimal = table.header("new_lower") is not None
        for row in table.rows:
            ident = str(row["id"])
            scale = _number(row.get("mm_per_unit")) or units.get(ident, ("mm", 1.0))[1]

            def mm(key):
                v = _number(row.get(key))
                return None if v is None else v * scale

            kept = row.get("kept_because")
            entry = {"id": ident, "locked": str(row.get("locked") or "").lower() == "yes",
                     "at_limit": row.get("at_limit") or row.get("binding") or None,
                     "kept": bool(kept), "reason": kept or "", "cost": _number(row.get("cost"))}
            if optimal:
                entry.update(old_lower=mm("old_lower"), old_upper=mm("old_upper"),
                             lower=mm("new_lower"), upper=mm("new_upper"))
            else:
                entry.update(old_lower=mm("lower"), old_upper=mm("upper"), lower=mm("lower"),
                             upper=mm("upper"))
            allocation["rows"].append(entry)
    achieved = {"worst_case_min": num("Allocated worst case min"),
                "worst_case_max": num("Allocated worst case max"),
                "mean": num("Allocated RSS mean"), "sigma": num("Allocated RSS sigma"),
                "predicted_yield": num("Allocated predicted yield")}
    if any(v is not None for v in achieved.values()):
        allocation["achieved"] = achieved
    return allocation


def _monte_carlo(grids, rows: list[dict], num) -> dict | None:
    grid = grids[YIELD]
    statistics = _find(grid, "statistic", "value")
    if statistics is None and num("Monte Carlo yield") is None:
        return None
    stats = {normalise(r["statistic"]): _number(r.get("value"))
             for r in (statistics.rows if statistics else []) if r.get("statistic")}

    def stat(key: str, quantity: str):
        return stats.get(key) if stats.get(key) is not None else num(quantity)

    samples = stat("samples", "Samples")
    result = {"samples": int(samples) if samples is not None else None,
              "yield": stat("yield", "Monte Carlo yield"),
              "yield_ci95": [stat("yield_95_%_low", "Yield 95 % interval low"),
                             stat("yield_95_%_high", "Yield 95 % interval high")],
              "below_lower": stat("below_lower_limit", "Below the lower limit"),
              "above_upper": stat("above_upper_limit", "Above the upper limit"),
              "mean": stat("mean", "Monte Carlo mean"), "std": stat("std", "Monte Carlo std"),
              "min": stats.get("min"), "max": stats.get("max")}
    seed = stats.get("seed")
    result["seed"] = int(seed) if seed is not None else None
    if result["samples"] and result["yield"] is not None:
        result["failures"] = round((1.0 - result["yield"]) * result["samples"])
    row = next((r for r in rows if normalise(r["quantity"]) == "monte_carlo_yield"), None)
    result["bands"] = _bands_of(row)
    low = next((r for r in rows if normalise(r["quantity"]) == "yield_95_%_interval_low"), None)
    method = str((low or {}).get("note") or "").partition(": ")[2]  # 'allocated bands: ...'
    if method:
        result["interval"] = method
    histogram = _find(grid, "bin_lower", "bin_upper", "count")
    if histogram is not None and histogram.rows:
        lowers = [_number(v) for v in histogram.column("bin_lower")]
        uppers = [_number(v) for v in histogram.column("bin_upper")]
        counts = [_number(v) for v in histogram.column("count")]
        if None not in lowers + uppers + counts:
            result["histogram"] = {"edges": lowers + [uppers[-1]],
                                   "counts": [int(c) for c in counts]}
    percentiles = _find(grid, "percentile", "value")
    if percentiles is not None:
        result["percentiles"] = {f"{_number(r['percentile']):g}": _number(r.get("value"))
                                 for r in percentiles.rows
                                 if _number(r.get("percentile")) is not None}
    stages = _find(grid, "stage", "min", "mean", "max")
    if stages is not None:
        result["stages"] = {str(r["stage"]): {k: _number(r.get(k))
                                              for k in ("min", "mean", "max", "std")}
                            for r in stages.rows if r.get("stage")}
    pareto = _find(grids[SENSITIVITY], "rank", "id")
    if pareto is not None:
        key = "monte_carlo_variance_share"
        header = pareto.header(key)
        if header is not None:
            result["variance_share"] = {str(r["id"]): _number(r.get(key)) for r in pareto.rows
                                        if r.get("id") and _number(r.get("rank")) is not None}
            match = re.search(r"\((\w+) bands", header)
            result["bands"] = result["bands"] or (match.group(1) if match else None)
    return result


def _profile(grids) -> dict | None:
    grid = grids[PROFILE]
    if grid is None:
        return None
    values = _find(grid, "quantity", "value")
    curve = _find(grid, "curve_phi", "curve_clearance")
    points = _find(grid, "phi", "clearance")
    quantities = {normalise(r["quantity"]): _number(r.get("value"))
                  for r in (values.rows if values else []) if r.get("quantity")}
    profile = {"equidistant_modification": quantities.get("equidistant_modification"),
               "shift_modification": quantities.get("shift_modification"),
               "backlash": quantities.get("modification_backlash")}
    if points is not None:  # Phi [rad] comes first: 'phi' is the radians (as the JSON)
        profile["phi"] = [_number(r.get("phi")) for r in points.rows]
        profile["clearance"] = [_number(r.get("clearance")) for r in points.rows]
        if points.header("target") is not None:
            profile["target"] = [_number(r.get("target")) for r in points.rows]
    if curve is not None:
        profile["curve"] = {"phi": [_number(r.get("curve_phi")) for r in curve.rows],
                            "clearance": [_number(r.get("curve_clearance")) for r in curve.rows]}
    return profile


# ---------------------------------------------------------------------------------------------
# batches
# ---------------------------------------------------------------------------------------------

def _from_batch_result(batch) -> Loaded:
    """A BatchResult of this run: its document, each entry with its run's document (kept in
    memory, or the JSON it wrote into the batch's output folder)."""
    document = batch.to_dict()
    for entry, item in zip(batch.entries, document["files"]):
        if entry.document is not None:
            item.setdefault("document", entry.document)
    return _batch(document, getattr(batch, "folder", None) or Path.cwd(), "run")


def _from_folder(folder: Path) -> Loaded:
    """A batch output folder: only the files its manifest names, checked against their
    SHA-256 (:func:`tolalloc.manifest.read_manifest`; without a complete manifest the folder
    is refused as incomplete), the batch document ``summary.json`` first."""
    manifest = read_manifest(folder)
    named = manifest["files"]
    candidate = folder / "summary.json"
    if candidate.name not in named:
        raise InputError(f"'{folder}': its {MANIFEST} names no summary.json; run the batch "
                         "again into this folder.")
    try:
        document = json.loads(read_regular(candidate).decode("utf-8"))
    except (OSError, InputError, UnicodeDecodeError, ValueError) as error:
        raise InputError(f"'{candidate}': not a readable batch document ({error}).") from None
    if not (isinstance(document, dict) and isinstance(document.get("files"), list)):
        raise InputError(f"'{candidate}' is not a batch document (it has no 'files').")
    loaded = _batch(document, folder, "json", allowed={folder / n for n in named})
    loaded.files.insert(0, SourceFile("batch document", candidate.name, candidate,
                                      file_sha256(candidate)))
    return loaded


def _share(row: dict, ppm: str, share: str) -> float | None:
    """A share below / above the window: the ``ppm`` column / 1e6, or the ``share`` column of
    a summary written before the ppm columns."""
    value = _number(row.get(ppm))
    return value / 1e6 if value is not None else _number(row.get(share))


def _consolidated(grid) -> dict:
    """A batch document from the Consolidated table of a batch summary workbook."""
    table = _find(grid, "file", "status")
    if table is None:
        raise InputError("The batch summary workbook has no Consolidated table (File, "
                         "Status, ...); write it with `tolalloc batch ... -o OUTDIR`.")
    files = []
    for row in table.rows:
        low, high = _number(row.get("yield_95_%_low")), _number(row.get("yield_95_%_high"))
        problem = row.get("first_problem")
        measured = None
        if _number(row.get("as_measured_yield")) is not None:
            m_low = _number(row.get("as_measured_95_%_low"))
            m_high = _number(row.get("as_measured_95_%_high"))
            measured = {"yield": _number(row.get("as_measured_yield")),
                        "yield_ci95": [m_low, m_high],
                        "below_lower": _share(row, "as_measured_ppm_below", ""),
                        "above_upper": _share(row, "as_measured_ppm_above", "")}
        verdict = row.get("verdict")
        files.append({
            "path": str(row.get("path") or row.get("file")), "name": row.get("file"),
            "kind": row.get("kind") or "workbook", "status": row.get("status"),
            "problems": [str(problem)] if problem else [], "supplier": row.get("supplier"),
            "model": row.get("model"), "unit": row.get("unit"),
            "limits": {"lower": _number(row.get("lower_limit")),
                       "upper": _number(row.get("upper_limit"))},
            "nominal": _number(row.get("nominal")),
            "worst_case": {"min": _number(row.get("worst_case_min")),
                           "max": _number(row.get("worst_case_max"))},
            "rss": {"min": _number(row.get("rss_min")), "max": _number(row.get("rss_max"))},
            "mean": _number(row.get("mean")), "std": _number(row.get("sigma")),
            "yield": _number(row.get("yield")),
            "yield_ci95": [low, high] if low is not None and high is not None else None,
            "below_lower": _share(row, "ppm_below", "below_lower"),
            "above_upper": _share(row, "ppm_above", "above_upper"),
            "as_measured": measured,
            "samples": _number(row.get("samples")), "bands": row.get("yield_bands"),
            "allocation_status": row.get("allocation"), "seed": _number(row.get("seed")),
            "verdict": ({"status": str(verdict).lower(), "reason": row.get("verdict_reason")}
                        if verdict else None),
            "json": row.get("json_document"), "output": row.get("results_workbook"),
        })
    return {"tool": {"name": "tolalloc", "version": None}, "files": files}


def _entry_document(item: dict, base: Path, notes: list[str],
                    allowed: set[Path] | None = None) -> tuple[dict | None, list]:
    """A batch entry's own run document and the files it came from (module docstring);
    ``allowed``: the only files that may be read (a batch folder's manifest)."""
    if isinstance(item.get("document"), dict):
        return item["document"], []
    stem = Path(str(item.get("path") or "")).stem
    named = [item.get(k) for k in ("json", "document_path", "output", "results")
             if isinstance(item.get(k), str)]
    candidates = [Path(p) if Path(p).is_absolute() else base / p for p in named]
    if stem:
        candidates += [base / f"{stem}.json", base / f"{stem}.results.xlsx"]
    for candidate in candidates:
        if allowed is not None and candidate not in allowed or not candidate.is_file():
            continue
        try:
            loaded = load(candidate)
        except InputError as error:
            notes.append(f"{candidate.name}: not used for {stem}: {error}")
            continue
        if loaded.kind == "run":
            notes.extend(f"{candidate.name}: {note}" for note in loaded.notes)
            return loaded.document, loaded.files
    return None, []


#: how the batch's file roles are called in the traceability block
_ROLES = {"base": "base design", "supplier": "supplier sheet", "workbook": "input workbook",
          "measurements": "measurement file"}


def _recorded(item: dict) -> list[SourceFile]:
    """The files a batch entry records with their SHA-256 (module docstring)."""
    found = []
    for record in item.get("files") or []:
        if not isinstance(record, dict) or not record.get("path"):
            continue
        role = _ROLES.get(record.get("role"), "input file")
        recorded = record.get("sha256")
        # the hash the batch recorded; the file at that path is not read (nor hashed) here
        found.append(SourceFile(role, Path(str(record["path"])).name, None,
                                recorded if isinstance(recorded, str) and recorded else None,
                                "recorded by the batch"))
    return found


def _batch(document: dict, base: Path, origin: str,
           allowed: set[Path] | None = None) -> Loaded:
    loaded = Loaded("batch", document, origin=origin)
    seen: set[tuple[str, str | None]] = set()

    def add(files) -> None:
        for f in files:
            key = (f.name, f.sha256)
            if key not in seen:
                seen.add(key)
                loaded.files.append(f)

    unchecked = False
    for item in document["files"]:
        if not isinstance(item, dict):
            continue
        run_document, files = _entry_document(item, base, loaded.notes, allowed)
        if run_document is not None:
            item["document"] = run_document
            unchecked = unchecked or (bool(files) and allowed is None)
        path = Path(str(item.get("path") or ""))
        recorded = _recorded(item)
        if recorded:
            add(f for f in files if f.role not in ("input workbook",))
            add(recorded)
        elif files:
            add(files)
        elif path.name:
            add([_file("input workbook", path.name, path if path.is_absolute() else None,
                       base / path, Path.cwd() / path)])
    if unchecked and origin != "run":
        loaded.notes.append(f"The inputs' documents were found beside the batch document, "
                            f"without a {MANIFEST} to show they are of the same run; report "
                            "the batch's output folder to have them checked.")
    return loaded

