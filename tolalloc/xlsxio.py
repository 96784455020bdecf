"""Low-level workbook input/output: safe paths, atomic saves, cached formula values, loss detection.

openpyxl is the only spreadsheet engine used at run time; this module closes three gaps it leaves:

* **Cached values.**  openpyxl writes every formula as ``<c><f>..</f><v/></c>``, without the value
  Excel would have stored, so readers that do not recalculate (pandas, ``data_only=True``, file
  previewers) see blanks.  :func:`save_workbook` post-processes the saved sheet XML and puts the
  caller's values into ``<v>`` (``t="str"`` for text, ``t="b"`` for booleans, ``t="e"`` for error
  values).  openpyxl also throws away the cached values of the user's own formulas when it loads a
  file; :func:`read_cached_values` reads them from the input's XML so they can be written back.
  ``fullCalcOnLoad="1"`` in ``xl/workbook.xml`` tells Excel to recalculate everything on opening,
  so a stale carried value never survives a visit to Excel.  (A carried value is stale for
  non-recalculating readers only if the writer changed a cell that user formula depends on.)
  LibreOffice ignores ``fullCalcOnLoad`` and trusts cached values unless its own setting says
  otherwise; see ``tests/libreoffice.py`` for how the tests force its recalculation.
* **Safety.**  Every file tolalloc writes (this workbook, a report, a batch's files) is checked
  by :func:`tolalloc.files.check_target` (regular files only, by a stat; a link only with
  ``--force``) and written by :func:`tolalloc.files.write_atomic`: to a temporary file in the
  target's folder, fsynced and moved over the target with :func:`os.replace`, so a failure
  leaves the target untouched.  The input is never written except by
  :func:`replace_in_place`, which keeps a backup first (the newest ``IN.xlsx.bak``, the
  earlier ones ``IN.xlsx.2.bak`` and ``IN.xlsx.3.bak``).  Outputs carry a
  marker (the custom document property :data:`MARKER_PROPERTY`, shown by Excel under File >
  Properties > Custom and kept when Excel or LibreOffice re-save the file) so that tolalloc
  replaces its own earlier results without ``--force`` but never silently overwrites someone
  else's file.
* **Losses.**  openpyxl drops shapes, text boxes, form controls, slicers, sparklines, VBA (unless
  kept), images (without Pillow) and more, and re-writes charts.  :func:`detect_losses` reads the
  input package and says, per sheet and part, what will be dropped or altered.

Output naming: ``IN.xlsx -> IN.results.xlsx`` beside the input; a macro workbook
``IN.xlsm -> IN.results.xlsm`` so its VBA comes back with it (a ``.xlsx`` file cannot hold macros);
templates ``.xltx``/``.xltm`` give ``.xlsx``/``.xlsm`` workbooks.

The sheet XML rewrite relies on the element layout of the OOXML schema (``<f>`` is the first child
of ``<c>``, followed by ``<v>``; ECMA-376 Part 1, 18.3.1.4) and on openpyxl writing the main
namespace as the default namespace; it is a single regular-expression pass over the bytes, so the
namespaces and everything else in the part stay exactly as openpyxl wrote them.  Reading cached
values uses a similar pass over the input (what Excel, LibreOffice and openpyxl write) and falls
back to a defused streaming XML parser for anything unusual (cells without ``r``, CDATA, DTDs).
"""
from __future__ import annotations

import datetime as _datetime
import io
import math
import numbers
import os
import re
import secrets
import warnings
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape

import defusedxml.ElementTree as SafeET
import openpyxl
from openpyxl.packaging.custom import StringProperty
from openpyxl.packaging.manifest import Manifest, Override
from openpyxl.utils.datetime import to_excel
from openpyxl.workbook.properties import CalcProperties
from openpyxl.workbook.workbook import Workbook
from openpyxl.xml.constants import SHARED_STRINGS, XLSM, XLSX
from openpyxl.xml.functions import tostring

from tolalloc import __version__
from tolalloc.errors import OutputError, WorkbookError
from tolalloc.files import (MARKER_PROPERTY, check_target, content_part, is_tolalloc_output,
                            not_an_output, write_atomic)
from tolalloc.iotools import load_book
from tolalloc.iotools.cells import printable
from tolalloc.iotools.xlsx import (ERROR_CODES, ExcelError, Unreadable, relationship_targets,
                                   relationships_part)

__all__ = [
    "ERROR_CODES",
    "ExcelError",
    "CellKey",
    "LoadedWorkbook",
    "default_output_path",
    "check_output_path",
    "save_workbook",
    "backup_path",
    "replace_in_place",
    "sheet_parts",
    "read_cached_values",
    "detect_losses",
    "load_for_update",
]

#: (sheet title, cell coordinate such as ``"B7"``)
CellKey = tuple[str, str]

_WORKBOOK_SUFFIXES = {".xlsx": ".xlsx", ".xlsm": ".xlsm", ".xltx": ".xlsx", ".xltm": ".xlsm"}
_MACRO_SUFFIXES = {".xlsm", ".xltm"}

_REL_NS = "http://schemas.openxmlformats.org/officeDocument/2006/relationships"


# --------------------------------------------------------------------------------------------
# Output paths
# --------------------------------------------------------------------------------------------

def default_output_path(input_path: str | os.PathLike) -> Path:
    """Return the default results file beside ``input_path``: ``IN.xlsx -> IN.results.xlsx``.

    ``.xlsm`` stays ``.xlsm`` (its macros are kept), templates become workbooks
    (``.xltx -> .results.xlsx``, ``.xltm -> .results.xlsm``).  Re-running on an output does not
    stack suffixes: ``IN.results.xlsx -> IN.results.xlsx`` (it replaces its own earlier results).
    """
    path = Path(input_path)
    suffix = _WORKBOOK_SUFFIXES.get(path.suffix.lower(), ".xlsx")
    stem = path.stem
    if not stem.lower().endswith(".results"):
        stem += ".results"
    return path.with_name(stem + suffix)


def _lock_files(path: Path) -> list[Path]:
    """Lock files Excel (``~$name``) and LibreOffice (``.~lock.name#``) keep beside an open file."""
    candidates = [path.with_name("~$" + path.name), path.with_name(f".~lock.{path.name}#")]
    return [p for p in candidates if p.exists()]


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return a.resolve() == b.resolve()


def check_output_path(path: str | os.PathLike, *, input_path: str | os.PathLike,
                      overwrite: bool = False, in_place: bool = False) -> Path:
    """Check that results may be written to ``path``; return it (:func:`_check_output_path`).

    A path the operating system cannot even look at (a name too long, a loop of links) is an
    OutputError saying so."""
    try:
        return _check_output_path(path, input_path=input_path, overwrite=overwrite,
                                  in_place=in_place)
    except OSError as error:
        raise OutputError(f"The output '{path}' cannot be used ({error.strerror or error}); "
                          "choose another file name with -o.") from None


def _check_output_path(path: str | os.PathLike, *, input_path: str | os.PathLike,
                       overwrite: bool = False, in_place: bool = False) -> Path:
    """Check that results may be written to ``path``; return it as a :class:`Path`.

    Parameters
    ----------
    path : output workbook path
    input_path : the workbook the results are computed from
    overwrite : replace an existing file that tolalloc did not write (``--force``)
    in_place : ``--in-place`` mode; then ``path`` must be the input itself

    Raises
    ------
    OutputError
        if the output is the input (without ``in_place``), has a suffix other than ``.xlsx`` /
        ``.xlsm`` (``.xlsm`` only for a macro input), breaks a rule of :func:`check_target`
        (a folder, a link, a pipe or device, a missing or read-only folder), is open in a
        spreadsheet application (lock file present), or exists and was not written by tolalloc
        (checked by :func:`is_tolalloc_output`) while ``overwrite`` is false.
    """
    path, input_path = Path(path), Path(input_path)
    if in_place:
        if not _same_file(path, input_path):
            raise OutputError(f"In-place mode writes the input '{input_path}' itself, not '{path}'; "
                              "drop -o or drop --in-place.")
    elif _same_file(path, input_path):
        raise OutputError(f"The output '{path}' is the input workbook; tolalloc never overwrites its "
                          "input. Choose another file with -o, or pass --in-place to update the input "
                          "(a backup is kept).")
    if path.suffix.lower() not in (".xlsx", ".xlsm"):
        raise OutputError(f"The output '{path}' must end in .xlsx (or .xlsm for a workbook with macros); "
                          "choose another name with -o.")
    if path.suffix.lower() == ".xlsm" and input_path.suffix.lower() not in _MACRO_SUFFIXES:
        raise OutputError(f"The output '{path}' ends in .xlsm but the input '{input_path.name}' has no "
                          "macros; Excel refuses to open a macro-free workbook named .xlsm. Use .xlsx.")
    check_target(path, overwrite=overwrite or in_place)
    locks = _lock_files(path) if path.exists() else []
    if locks:  # even with --force: replacing a file open in Excel loses the user's edits
        raise OutputError(f"'{path}' is open in a spreadsheet application (lock file '{locks[0].name}'); "
                          f"close it there and run again, or delete the lock file if it is stale.")
    if path.exists() and not (overwrite or in_place) and not is_tolalloc_output(path):
        raise not_an_output(path, "-o to choose another file")
    return path


# --------------------------------------------------------------------------------------------
# Saving
# --------------------------------------------------------------------------------------------

def _set_marker(workbook: Workbook, present: bool) -> None:
    props = workbook.custom_doc_props
    for prop in list(props):
        if prop.name == MARKER_PROPERTY:
            props.props.remove(prop)
    if present:
        props.append(StringProperty(name=MARKER_PROPERTY, value=__version__))


def _encode_value(value: object, key: CellKey, epoch) -> tuple[bytes, bytes]:
    """Return (`` t="..."`` attribute or b"", ``<v>..</v>`` element or b"") for a cached value."""
    kind = type(value)
    if kind is float or kind is int:  # the common case first; bool is not int here
        pass
    elif value is None:
        return b"", b""
    elif isinstance(value, ExcelError):
        return b' t="e"', b"<v>" + escape(str(value)).encode() + b"</v>"
    elif isinstance(value, bool) or getattr(getattr(value, "dtype", None), "kind", "") == "b":
        # numpy.bool_ is no bool subclass; it is recognised by its dtype
        return b' t="b"', b"<v>1</v>" if value else b"<v>0</v>"
    elif isinstance(value, str):
        return b' t="str"', b"<v>" + escape(value).encode("utf-8") + b"</v>"
    elif isinstance(value, (_datetime.datetime, _datetime.date, _datetime.time, _datetime.timedelta)):
        value = to_excel(value, epoch)
    elif not isinstance(value, numbers.Real):
        raise TypeError(f"The cached value of {key[0]}!{key[1]} has type {kind.__name__}; "
                        "use a number, str, bool, date/time, ExcelError or None.")
    if isinstance(value, numbers.Integral):
        return b"", b"<v>%d</v>" % int(value)
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"The cached value of {key[0]}!{key[1]} is {number}, which a spreadsheet "
                         "cannot store; pass ExcelError('#NUM!') or None instead.")
    return b"", b"<v>" + repr(number).encode() + b"</v>"


# a formula cell as openpyxl writes it: <c r=".." ...><f ..>text</f><v>..</v> (or <v />)
_FORMULA_CELL = re.compile(
    rb'<c\b(?P<before>[^>]*?\sr=")(?P<r>[A-Z]+[0-9]+)(?P<after>"[^>]*?)(?<!/)>'
    rb'(?P<f><f\b[^>]*?(?:/>|>[^<]*</f>))'
    rb'(?:<v\s*/>|<v>[^<]*</v>|<v\s*>\s*</v>)?'
)
_T_ATTR = re.compile(rb'\st="[^"]*"')


def _fill_sheet_xml(xml: bytes, values: Mapping[bytes, tuple[bytes, bytes]], sheet: str) -> bytes:
    """Put encoded cached values ({coordinate: encoded}) into the formula cells of one sheet part.

    Every coordinate must be found as a formula cell (ValueError otherwise).
    """
    found: set[bytes] = set()

    def substitute(match: re.Match) -> bytes:
        coordinate = match.group("r")
        encoded = values.get(coordinate)
        if encoded is None:
            return match.group(0)
        found.add(coordinate)
        before, after = match.group("before"), match.group("after")
        if b' t="' in before or b' t="' in after:
            before, after = _T_ATTR.sub(b"", before), _T_ATTR.sub(b"", after)
        kind, value = encoded
        return b"".join((b"<c", before, coordinate, after, kind, b">", match.group("f"), value))

    result = _FORMULA_CELL.sub(substitute, xml)
    if len(found) != len(values):
        missing = sorted(c.decode() for c in set(values) - found)
        shown = ", ".join(missing[:10]) + (" ..." if len(missing) > 10 else "")
        raise ValueError(f"cached_values names cells of sheet '{sheet}' that hold no formula: {shown}")
    return result


def _relationship_targets(archive: zipfile.ZipFile, part: str) -> list[tuple[str, str, str]]:
    """Return (id, type, absolute target part) of the relationships of ``part`` (internal only)."""
    member = content_part(archive, relationships_part(part))
    if member is None:
        return []
    with archive.open(member) as stream:
        return relationship_targets(SafeET.iterparse(stream), part)


def sheet_parts(archive: zipfile.ZipFile) -> dict[str, str]:
    """Map each sheet title to its part name (``xl/worksheets/sheet1.xml``), in workbook order.

    Uses ``xl/workbook.xml`` (sheet names and relationship ids) and ``xl/_rels/workbook.xml.rels``;
    chart sheets are included (their parts lie under ``xl/chartsheets/``).
    """
    workbook_part = "xl/workbook.xml"
    for _, kind, target in _relationship_targets(archive, ""):
        if kind.endswith("/officeDocument"):
            workbook_part = target
    targets = {rid: target for rid, _, target in _relationship_targets(archive, workbook_part)}
    root = SafeET.fromstring(archive.read(content_part(archive, workbook_part) or workbook_part))
    result = {}
    for element in root.iter():
        if _local(element.tag) == "sheet":
            rid = element.get(f"{{{_REL_NS}}}id") or element.get(
                "{http://purl.oclc.org/ooxml/officeDocument/relationships}id")
            if rid in targets:
                result[element.get("name")] = targets[rid]
    return result


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _post_process(raw: bytes, destination, cached_values: Mapping[CellKey, object], epoch) -> None:
    """Copy the zip package ``raw`` to the open file ``destination``, filling cached values."""
    by_sheet: dict[str, dict[bytes, tuple[bytes, bytes]]] = {}
    for (sheet, coordinate), value in cached_values.items():
        coordinate = coordinate.replace("$", "").upper()
        by_sheet.setdefault(sheet, {})[coordinate.encode()] = _encode_value(value, (sheet, coordinate), epoch)
    with zipfile.ZipFile(io.BytesIO(raw)) as source:
        parts = sheet_parts(source)
        unknown = sorted(set(by_sheet) - set(parts))
        if unknown:
            raise ValueError(f"cached_values names sheets that are not in the workbook: {unknown}; "
                             f"the sheets are {list(parts)}")
        rewrite = {parts[sheet]: sheet for sheet in by_sheet}
        with zipfile.ZipFile(destination, "w", zipfile.ZIP_DEFLATED) as target:
            for info in source.infolist():
                data = source.read(info.filename)
                if info.filename in rewrite:
                    sheet = rewrite[info.filename]
                    data = _fill_sheet_xml(data, by_sheet[sheet], sheet)
                copy = zipfile.ZipInfo(info.filename, date_time=info.date_time)
                copy.compress_type = zipfile.ZIP_DEFLATED
                copy.external_attr = info.external_attr
                target.writestr(copy, data)


#: a temporary file of ours older than this was left by a killed run and is removed
def save_workbook(workbook: Workbook, path: str | os.PathLike, *,
                  cached_values: Mapping[CellKey, object] | None = None,
                  recalc_on_load: bool = True, mark_as_output: bool = True,
                  follow_link: bool = True) -> None:
    """Save ``workbook`` to ``path`` (:func:`write_atomic`), with cached formula values and the
    tolalloc marker.

    Parameters
    ----------
    workbook : openpyxl workbook; its ``calculation.fullCalcOnLoad`` and custom document
        properties are updated (marker :data:`MARKER_PROPERTY`)
    path : target file; replaced only once the new file is complete and synced
    cached_values : {(sheet title, coordinate): value} for formula cells; value is a number,
        str, bool, date/time, :class:`ExcelError` or None (no cached value).  Every named cell
        must hold a formula in the saved workbook (ValueError otherwise).
    recalc_on_load : write ``<calcPr fullCalcOnLoad="1"/>`` so Excel recalculates on opening
    mark_as_output : write the marker that lets a later run replace this file; False for
        templates and samples, which users fill in and must never lose to a run
    follow_link : see :func:`write_atomic`

    Raises
    ------
    OutputError  if the file cannot be written (the target is left as it was)
    ValueError, TypeError  for cached values that name non-formula cells or cannot be stored
    """
    if workbook.calculation is None:  # a package without <calcPr> (Google Sheets, generators)
        workbook.calculation = CalcProperties()
    workbook.calculation.fullCalcOnLoad = bool(recalc_on_load)
    _set_marker(workbook, mark_as_output)

    def write(handle) -> None:
        buffer = io.BytesIO()
        workbook.save(buffer)
        if cached_values:
            _post_process(buffer.getvalue(), handle, cached_values, workbook.epoch)
        else:
            handle.write(buffer.getvalue())

    write_atomic(path, write, follow_link=follow_link)


# --------------------------------------------------------------------------------------------
# In-place mode
# --------------------------------------------------------------------------------------------

#: backups kept by ``--in-place``: ``IN.xlsx.bak`` (the newest), ``IN.xlsx.2.bak``, ``IN.xlsx.3.bak``
BACKUPS_KEPT = 3


def backup_path(path: str | os.PathLike, number: int = 1) -> Path:
    """The ``number``-th newest backup of ``path``: ``IN.xlsx.bak``, ``IN.xlsx.2.bak``, ..."""
    path = Path(path)
    return path.with_name(path.name + ".bak" if number == 1 else f"{path.name}.{number}.bak")


def _copy_exclusive(source: Path, target: Path) -> None:
    """Copy ``source`` to a new file ``target`` (never replacing one), synced, with its times."""
    with open(source, "rb") as reader, open(target, "xb") as writer:
        while chunk := reader.read(1 << 20):
            writer.write(chunk)
        writer.flush()
        os.fsync(writer.fileno())
    status = source.stat()
    os.utime(target, ns=(status.st_atime_ns, status.st_mtime_ns))


def _undo(done: list[tuple[Path, Path]]) -> None:
    """Put renamed backups back under their old names, the last rename first."""
    for old, new in reversed(done):
        try:
            os.replace(new, old)
        except OSError:
            pass  # it keeps its new name: still a backup, under the next number


def replace_in_place(input_path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Update ``input_path`` in place: back it up, then call ``write(input_path)``; return the backup.

    ``write`` must save through :func:`save_workbook` (temporary file + atomic replace), so the
    input is either the old or the complete new file.  The backups rotate as log files do: the
    input's current bytes become ``IN.xlsx.bak``, the earlier ``.bak`` becomes ``.2.bak`` and so
    on; the oldest of :data:`BACKUPS_KEPT` is removed only once ``write`` has succeeded.  If
    ``write`` fails, every backup is back under its old name (the input is unchanged) and the
    error propagates.
    """
    input_path = Path(input_path)
    newest = backup_path(input_path)
    oldest = backup_path(input_path, BACKUPS_KEPT)
    dropped = input_path.with_name(f".{oldest.name}.{secrets.token_hex(4)}.old")
    renames = [(oldest, dropped)] + [(backup_path(input_path, n - 1), backup_path(input_path, n))
                                     for n in range(BACKUPS_KEPT, 1, -1)]
    done: list[tuple[Path, Path]] = []
    try:
        for old, new in renames:
            if old.exists():
                os.replace(old, new)
                done.append((old, new))
        try:
            _copy_exclusive(input_path, newest)
        except OSError as error:
            if not isinstance(error, FileExistsError):  # not someone else's file: our partial copy
                newest.unlink(missing_ok=True)
            raise
    except OSError as error:
        _undo(done)
        raise OutputError(f"Cannot back up '{input_path}' to '{newest}': {error.strerror or error}; "
                          "check the folder's permissions, or write to another file with -o "
                          "instead of --in-place.") from error
    try:
        write(input_path)
    except BaseException:
        newest.unlink(missing_ok=True)
        _undo(done)
        raise
    dropped.unlink(missing_ok=True)
    return newest


# --------------------------------------------------------------------------------------------
# Reading cached values
# --------------------------------------------------------------------------------------------



def read_cached_values(path: str | os.PathLike, skip: tuple[str, ...] = ()
                       ) -> dict[CellKey, object]:
    """Return the cached value of every formula cell of the workbook at ``path``.

    Read from the sheet XML by :mod:`tolalloc.iotools.xlsx` (nothing is recalculated: the
    values are those the application that last saved the file stored). Formula cells without
    a cached value, or with one that makes no sense, are left out. Values are int/float, str,
    bool, datetime (dates by the cell's number format or type ``d``) or :class:`ExcelError`;
    keys are (sheet title, coordinate). Sheets in ``skip`` (already read) are not parsed.
    """
    result: dict[CellKey, object] = {}
    with load_book(path) as book:
        for title in book.titles:
            if title in skip:
                continue
            for cell in book.sheet(title).cells():
                if cell.formula is not None and cell.value is not None \
                        and not isinstance(cell.value, Unreadable):
                    result[(title, cell.coordinate)] = cell.value
    return result


# --------------------------------------------------------------------------------------------
# Loss detection
# --------------------------------------------------------------------------------------------

def _pillow_available() -> bool:
    try:
        import PIL  # noqa: F401  (openpyxl reads images only through Pillow)
    except ImportError:
        return False
    return True


_SHEET_EXTENSIONS = {
    # local element name inside a worksheet <extLst>: (what, consequence)
    "sparklineGroups": ("sparklines", "dropped"),
    "conditionalFormattings": ("Excel 2010 conditional formatting (data bars, icon sets or rules "
                               "that refer to other sheets)", "dropped"),
    "dataValidations": ("Excel 2010 data validation (lists that refer to other sheets)", "dropped"),
    "slicerList": ("slicers", "dropped"),
    "timelineRefs": ("timelines", "dropped"),
    "protectedRanges": ("protected ranges", "dropped"),
    "ignoredErrors": ("ignored-error settings", "dropped"),
    "webExtensions": ("web add-in parts", "dropped"),
}

_PACKAGE_PARTS = [
    # (folder or part prefix, what, consequence)
    ("xl/slicers/", "slicers", "dropped"),
    ("xl/slicerCaches/", "slicer caches", "dropped"),
    ("xl/timelines/", "timelines", "dropped"),
    ("xl/timelineCaches/", "timeline caches", "dropped"),
    ("xl/threadedComments/", "threaded comments (replies and mentions)", "dropped; each thread's first "
     "comment is kept as a plain note"),
    ("xl/connections.xml", "data connections", "dropped; queries will no longer refresh"),
    ("xl/queryTables/", "query tables", "dropped; queries will no longer refresh"),
    ("xl/model/", "the Power Pivot data model", "dropped"),
    ("customXml/", "custom XML parts (Power Query definitions, document-management metadata)", "dropped"),
    ("xl/richData/", "pictures in cells and linked data types", "dropped"),
    ("xl/macrosheets/", "Excel 4 macro sheets", "dropped"),
    ("xl/dialogsheets/", "dialog sheets", "dropped"),
    ("xl/printerSettings/", "printer driver settings (page setup itself is kept)", "dropped"),
    ("xl/webextensions/", "web add-ins", "dropped"),
]


@dataclass
class _Finding:
    sheet: str | None
    what: str
    part: str
    consequence: str
    names: list[str] = field(default_factory=list)

    def message(self) -> str:
        where = f"Sheet '{self.sheet}'" if self.sheet else "Workbook"
        names = ""
        if self.names:
            shown = ", ".join(f'"{n}"' for n in self.names[:5])
            names = f" ({shown}{', ...' if len(self.names) > 5 else ''})"
        return f"{where}: {self.what}{names} in {self.part} will be {self.consequence}."


def _drawing_findings(archive, part: str, sheet: str, pillow: bool) -> list[_Finding]:
    """Classify the objects of one DrawingML part (ECMA-376 Part 1, 20.5)."""
    member = content_part(archive, part)
    if member is None:
        return []
    root = SafeET.fromstring(archive.read(member))
    groups: dict[str, list[str]] = {}
    for anchor in root:
        if _local(anchor.tag) not in ("twoCellAnchor", "oneCellAnchor", "absoluteAnchor"):
            continue
        for obj in anchor:
            kind = _local(obj.tag)
            if kind in ("from", "to", "pos", "ext", "clientData"):
                continue
            name = next((el.get("name", "") for el in obj.iter() if _local(el.tag) == "cNvPr"), "")
            if kind == "sp":
                text_box = any(_local(el.tag) == "cNvSpPr" and el.get("txBox") in ("1", "true")
                               for el in obj.iter())
                kind = "text box" if text_box else "shape"
            elif kind == "graphicFrame":
                uris = {el.get("uri") for el in obj.iter() if _local(el.tag) == "graphicData"}
                kind = "chart" if any(u and u.endswith("/chart") for u in uris) else "graphic frame"
            elif kind == "AlternateContent":
                kind = "form control or Office 2010 object"
            groups.setdefault(kind, []).append(name)
    findings = []
    for kind, names in groups.items():
        count = len(names)
        if kind == "chart":
            findings.append(_Finding(sheet, f"{count} chart{'s' * (count > 1)}", part,
                                     "re-written by openpyxl: data, series and axes are kept, but "
                                     "chart-area fill, border and corners, chart styles and colour "
                                     "schemes may change", names))
        elif kind == "pic":
            if not pillow:
                findings.append(_Finding(sheet, f"{count} picture{'s' * (count > 1)}", part,
                                         "dropped: openpyxl keeps images only when Pillow is installed "
                                         "(pip install pillow)", names))
        else:
            label = {"shape": "shape", "text box": "text box", "grpSp": "group of shapes",
                     "cxnSp": "connector line", "graphic frame": "SmartArt or other graphic",
                     "contentPart": "ink drawing"}.get(kind, kind)
            plural = label + ("es" if label.endswith(("x", "s")) else "s") if count > 1 else label
            findings.append(_Finding(sheet, f"{count} {plural}", part,
                                     "dropped: openpyxl cannot write shapes, text boxes or other "
                                     "drawn objects; copy them from the input if needed", names))
    return findings


_VML_OBJECT = re.compile(rb'ObjectType="([A-Za-z]+)"')
_EXT_CHILD = re.compile(rb'<(?:[\w.-]+:)?(\w+)[\s>/]')
_EXT_BLOCK = re.compile(rb'<(?P<prefix>[\w.-]+:)?ext\b[^>]*?uri="(?P<uri>[^"]*)"[^>]*>(?P<body>.*?)</(?P=prefix)?ext>',
                        re.DOTALL)


def _sheet_findings(archive, sheet: str, part: str, pillow: bool) -> list[_Finding]:
    findings: list[_Finding] = []
    member = content_part(archive, part)
    if member is None:
        return findings
    xml = archive.read(member)
    # worksheet extensions (openpyxl writes no <extLst>); each <ext> names its content by its
    # first child element; x14:id pointers inside rules are skipped (they point into these)
    tail = xml[max(xml.rfind(b"</sheetData>"), 0):] if "/worksheets/" in part else b""
    seen = set()
    for block in _EXT_BLOCK.finditer(tail):
        child = _EXT_CHILD.search(block.group("body"))
        local = child.group(1).decode() if child else ""
        if local == "id" or local in seen:
            continue
        seen.add(local)
        what, fate = _SHEET_EXTENSIONS.get(local, (f"an Excel extension ({block.group('uri').decode()})",
                                                   "dropped"))
        findings.append(_Finding(sheet, what, part, fate))
    for element, what in ((b"<oleObjects", "embedded OLE objects"), (b"<controls", "ActiveX or form controls"),
                          (b"<picture ", "the sheet background picture"),
                          (b"<legacyDrawingHF", "header/footer pictures")):
        if re.search(rb"<(?:\w+:)?" + element[1:] + rb"[\s>/]", xml):
            findings.append(_Finding(sheet, what, part, "dropped"))
    for _, kind, target in _relationship_targets(archive, part):
        kind = kind.rsplit("/", 1)[-1]
        if kind == "drawing":
            findings.extend(_drawing_findings(archive, target, sheet, pillow))
        elif kind == "vmlDrawing":
            vml_member = content_part(archive, target)
            if vml_member is not None:
                types = {t.decode() for t in _VML_OBJECT.findall(archive.read(vml_member))} - {"Note"}
                if types:
                    findings.append(_Finding(sheet, "legacy form controls", target, "dropped",
                                             sorted(types)))
        elif kind == "pivotTable":
            findings.append(_Finding(sheet, "a pivot table", target,
                                     "re-written by openpyxl from its own model; refresh it in Excel "
                                     "and check its layout"))
    return findings


def detect_losses(path: str | os.PathLike, *, keep_vba: bool | None = None) -> list[str]:
    """Say what openpyxl would drop or alter when tolalloc re-writes the workbook at ``path``.

    Parameters
    ----------
    path : input workbook (read only)
    keep_vba : whether macros are kept (default: the input is ``.xlsm``/``.xltm``)

    Returns
    -------
    One complete sentence per finding, naming the sheet, the package part and what happens
    (dropped / re-written).  An empty list means nothing known is lost.
    """
    path = Path(path)
    if keep_vba is None:
        keep_vba = path.suffix.lower() in _MACRO_SUFFIXES
    pillow = _pillow_available()
    findings: list[_Finding] = []
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
        lowered = [n.lower() for n in names]
        vba = [n for n in names if n.lower().endswith("vbaproject.bin")]
        if vba and not keep_vba:
            findings.append(_Finding(None, "VBA macros", vba[0],
                                     "dropped: save the workbook as .xlsm (and write the results to a "
                                     ".xlsm file) to keep them"))
        for title, part in sheet_parts(archive).items():
            findings.extend(_sheet_findings(archive, title, part, pillow))
        for prefix, what, fate in _PACKAGE_PARTS:
            hits = [n for n, low in zip(names, lowered) if low.startswith(prefix.lower())]
            if hits:
                findings.append(_Finding(None, what, hits[0] if len(hits) == 1 else prefix, fate))
        if any(low.startswith("xl/activex/") for low in lowered) and not any(
                "ActiveX" in f.what for f in findings):
            findings.append(_Finding(None, "ActiveX controls", "xl/activeX/", "dropped"))
        if any(low.startswith("xl/embeddings/") for low in lowered) and not any(
                "OLE" in f.what for f in findings):
            findings.append(_Finding(None, "embedded objects", "xl/embeddings/", "dropped"))
        chart_styles = [n for n, low in zip(names, lowered)
                        if low.startswith("xl/charts/") and ("/style" in low or "/colors" in low)]
        if chart_styles and not any(f.what.endswith(("chart", "charts")) for f in findings):
            findings.append(_Finding(None, "chart style parts", "xl/charts/", "dropped"))
    return [finding.message() for finding in findings]


# --------------------------------------------------------------------------------------------
# Loading for update
# --------------------------------------------------------------------------------------------

# openpyxl warnings already covered by detect_losses' own, more specific, messages
_COVERED_WARNINGS = ("extension is not supported", "DrawingML support is incomplete",
                     "Unknown extension")


@dataclass
class LoadedWorkbook:
    """A user workbook opened for writing results.

    Attributes
    ----------
    workbook : the openpyxl workbook (formulas as text, macros kept when ``keep_vba``)
    cached_values : {(sheet, coordinate): value} the input stored for its formula cells
    formulas : {(sheet, coordinate): formula} of those cells as loaded, to detect later edits
    losses : messages of :func:`detect_losses`, plus any other openpyxl load warning
    keep_vba : whether the macros are kept
    """

    workbook: Workbook
    cached_values: dict[CellKey, object]
    formulas: dict[CellKey, str]
    losses: list[str]
    keep_vba: bool

    def carried_cached_values(self) -> dict[CellKey, object]:
        """Cached values of the user's formula cells that still hold the formula they had on loading.

        Pass these to :func:`save_workbook` together with the tool's own values.  A cell the
        writer replaced or removed drops out, so no stale value is attached to a new formula.
        """
        result = {}
        for key, value in self.cached_values.items():
            sheet, coordinate = key
            if sheet in self.workbook.sheetnames and key in self.formulas:
                if _formula_text(self.workbook[sheet][coordinate].value) == self.formulas[key]:
                    result[key] = value
        return result


def _formula_text(value: object) -> str | None:
    text = getattr(value, "text", value)  # ArrayFormula / DataTableFormula keep the text in .text
    return text if isinstance(text, str) and text.startswith("=") else None


def load_for_update(path: str | os.PathLike, *,
                    output_path: str | os.PathLike | None = None,
                    known: tuple[dict, tuple[str, ...]] = ({}, ())) -> LoadedWorkbook:
    """Open the user's workbook at ``path`` for writing results into a copy.

    Macros are kept when the input is ``.xlsm``/``.xltm`` and the output (``output_path``,
    default :func:`default_output_path`) is ``.xlsm``; external links and rich text in cells are
    kept; templates are turned into ordinary workbooks. A file in another format (.xls, .ods,
    .csv) becomes a new workbook holding its sheets' values (the input is never converted in
    place; what a copy cannot carry is said in ``losses``).

    Raises
    ------
    WorkbookError  if the file cannot be read, naming the file and the part

    ``known`` : (cached values, sheet titles) the reader already took from the file
    (:attr:`tolalloc.project.Project.cached_values`), so those sheets are not parsed again.
    """
    path = Path(path)
    output = Path(output_path) if output_path is not None else default_output_path(path)
    keep_vba = path.suffix.lower() in _MACRO_SUFFIXES and output.suffix.lower() == ".xlsm"
    with load_book(path) as book:  # the same container checks as the reader
        if book.format != "xlsx":
            return _converted_copy(book)
    try:
        losses = detect_losses(path, keep_vba=keep_vba)
        cached = dict(known[0])
        cached.update(read_cached_values(path, skip=known[1]))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            workbook = openpyxl.load_workbook(_with_content_types(path), keep_vba=keep_vba,
                                              keep_links=True, rich_text=True)
    except WorkbookError:
        raise
    except Exception as error:  # openpyxl raises whatever its parsers raise on a damaged part
        raise WorkbookError(f"Cannot read the workbook '{path}' for the results copy "
                            f"({type(error).__name__}: {error}); open it in Excel or LibreOffice, "
                            "save it again as .xlsx and retry, or run with --no-output.") from None
    for warning in caught:
        text = str(warning.message)
        if not any(covered in text for covered in _COVERED_WARNINGS):
            message = f"openpyxl reports while reading '{path.name}': {text}"
            if message not in losses:
                losses.append(message)
    workbook.template = False
    formulas = {}
    for key in cached:
        sheet, coordinate = key
        if sheet in workbook.sheetnames:
            text = _formula_text(workbook[sheet][coordinate].value)
            if text is not None:
                formulas[key] = text
    return LoadedWorkbook(workbook, cached, formulas, losses, keep_vba)


def _with_content_types(path: Path) -> Path | io.BytesIO:
    """``path``, or a copy of its package with a ``[Content_Types].xml`` when it has none.

    The reader finds parts through the relationships alone, openpyxl needs the manifest (ECMA-376
    Part 2, 10.1) to find the workbook and shared-strings parts; some generators leave it out.
    """
    with zipfile.ZipFile(path) as archive:
        if "[Content_Types].xml" in archive.namelist():
            return path
        workbook_part = "xl/workbook.xml"
        for _, kind, target in _relationship_targets(archive, ""):
            if kind.endswith("/officeDocument"):
                workbook_part = target
        has_vba = any(kind.endswith("/vbaProject")
                      for _, kind, _ in _relationship_targets(archive, workbook_part))
        manifest = Manifest()
        manifest.Override.append(Override("/" + workbook_part, XLSM if has_vba else XLSX))
        for _, kind, target in _relationship_targets(archive, workbook_part):
            if kind.endswith("/sharedStrings"):
                manifest.Override.append(Override("/" + target, SHARED_STRINGS))
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as copy:
            copy.writestr("[Content_Types].xml", tostring(manifest.to_tree()))
            for member in archive.infolist():
                copy.writestr(member, archive.read(member))
    buffer.seek(0)
    return buffer


def _converted_copy(book) -> LoadedWorkbook:
    """A new workbook with the values of every sheet of a foreign-format file."""
    workbook = Workbook()
    workbook.remove(workbook.active)
    for title in book.titles:
        sheet = book.sheet(title)
        ws = workbook.create_sheet(title[:31])
        for cell in sheet.cells():
            value = cell.value
            if isinstance(value, Unreadable):
                value = None
            elif isinstance(value, str):
                value = printable(value)
            target = ws.cell(row=cell.row, column=cell.column, value=value)
            if isinstance(value, str):
                target.data_type = "s"  # text from the file stays text, whatever it starts with
        for r1, c1, r2, c2 in sheet.merged:
            ws.merge_cells(start_row=r1, start_column=c1, end_row=r2, end_column=c2)
    losses = [f"'{Path(str(book.path)).name}' is a {book.format} file: the results copy is a new "
              ".xlsx workbook holding its values (formulas, formats and charts of the original are "
              "not carried over; the original is unchanged)"]
    return LoadedWorkbook(workbook, {}, {}, losses, False)
