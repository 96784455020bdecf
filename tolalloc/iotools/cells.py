"""The common form of a spreadsheet file as the readers see it: sheets of the cells that exist.

Every workbook loader of :mod:`tolalloc.iotools` (``xlsx``, ``calamine``, ``delimited``)
returns a :class:`Book`, so the reader that finds and interprets tables never depends on the
file format, and adding a format touches one module.

Why not a pandas DataFrame: ``tolalloc check`` must start in well under a second and pandas'
import alone costs about 0.3 s on the project machine; the readers of measured-data exports
(CMM, PPAP), which are larger and tabular by nature, return DataFrames.

Cells are sparse (``rows`` maps a row number to the cells present in it), so the cost of a
sheet follows the cells that exist, never its declared or used range: a stray note in XFD2
costs one cell, not 16,384.
"""
from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from ..errors import WorkbookError

_LETTERS = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"
#: characters XML 1.0 (and so a workbook) cannot hold: C0 controls other than tab, LF, CR
_CONTROL = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f]")


def printable(text: str) -> str:
    """Text without the control characters a workbook cannot store (a CSV may hold them)."""
    return _CONTROL.sub("", text)


def column_letter(column: int) -> str:
    """1 -> 'A', 27 -> 'AA', 16384 -> 'XFD'."""
    letters = ""
    while column > 0:
        column, remainder = divmod(column - 1, 26)
        letters = _LETTERS[remainder] + letters
    return letters


def column_index(letters: str) -> int:
    """'A' -> 1, 'XFD' -> 16384."""
    index = 0
    for letter in letters.upper():
        index = index * 26 + _LETTERS.index(letter) + 1
    return index


def split_reference(reference: str) -> tuple[int, int]:
    """'B7' -> (7, 2); '$B$7' also. ValueError if it is not a cell reference."""
    text = reference.replace("$", "").upper()
    split = 0
    while split < len(text) and text[split].isalpha():
        split += 1
    letters, digits = text[:split], text[split:]
    if not letters or not digits.isdigit() or len(letters) > 3:
        raise ValueError(f"{reference!r} is not a cell reference")
    return int(digits), column_index(letters)


@dataclass(slots=True)
class Cell:
    """One cell as a person sees it in the sheet.

    value : the typed value (str, float, int, bool, datetime/date/time, ExcelError) or None;
        for a formula, the result the application that saved the file stored (None when it
        stored none)
    formula : the formula text ('=...') of a formula cell, else None. A string cell is never
        a formula, whatever text it holds.
    percent : the number is formatted as a percentage (it holds 0.005 where 0.5% shows);
        known for .xlsx files
    """

    sheet: str
    row: int
    column: int
    value: object = None
    formula: str | None = None
    percent: bool = False

    @property
    def coordinate(self) -> str:
        return f"{column_letter(self.column)}{self.row}"

    @property
    def ref(self) -> str:
        return f"{self.sheet}!{self.coordinate}"

    @property
    def blank(self) -> bool:
        return self.value is None or (isinstance(self.value, str) and not self.value.strip())

    @property
    def empty(self) -> bool:
        """Blank and not a formula: nothing at all was typed here."""
        return self.blank and self.formula is None

    @property
    def text(self) -> str:
        """The value as text a person reads: '' when blank, ``3`` for the float 3.0, without
        the control characters a workbook cannot hold, stripped."""
        if self.blank:
            return ""
        value = self.value
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        return printable(str(value)).strip()


@dataclass
class Sheet:
    """The cells of one sheet.

    rows : row number -> {column number -> Cell}, only cells that hold a value or a formula
    merged : merged ranges as (first row, first column, last row, last column)
    hidden_rows, hidden_columns : the rows and columns a person does not see (hidden, or
        zero height), where the format says so (.xlsx; see ``visibility``)
    autofilter : the range of an autofilter that filters something out ('A4:F12'), or None
    visibility : whether the loader can see hidden rows and columns in this format
    """

    title: str
    rows: dict[int, dict[int, Cell]] = field(default_factory=dict)
    merged: list[tuple[int, int, int, int]] = field(default_factory=list)
    hidden: bool = False
    hidden_rows: set[int] = field(default_factory=set)
    hidden_columns: set[int] = field(default_factory=set)
    autofilter: str | None = None
    visibility: bool = True

    def cell(self, row: int, column: int) -> Cell:
        """The cell at (row, column); an empty Cell where nothing is."""
        found = self.rows.get(row, {}).get(column)
        return found if found is not None else Cell(self.title, row, column)

    def row_numbers(self) -> list[int]:
        return sorted(self.rows)

    def cells(self) -> Iterator[Cell]:
        for r in sorted(self.rows):
            row = self.rows[r]
            for c in sorted(row):
                yield row[c]

    @property
    def empty(self) -> bool:
        return not any(not cell.empty for row in self.rows.values() for cell in row.values())

    def merged_origin(self, row: int, column: int) -> tuple[int, int] | None:
        """The top-left cell of the merged range covering (row, column), if any."""
        for r1, c1, r2, c2 in self.merged:
            if r1 <= row <= r2 and c1 <= column <= c2:
                return r1, c1
        return None


@dataclass
class Book:
    """A spreadsheet file as sheets of cells (module docstring).

    titles : every sheet's title in file order; sheets are parsed on first use by ``load``
    defined_names : workbook-level defined names -> their formula text ('Sheet1!$B$2')
    format : 'xlsx', 'xls', 'ods', 'csv', ... (what the content is, not its extension)
    notes : what the loader assumed or converted (said in the check report)
    """

    path: object
    format: str
    titles: list[str]
    load: Callable[[str], Sheet]
    defined_names: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    close: Callable[[], None] = field(default=lambda: None, repr=False)
    _cache: dict[str, Sheet] = field(default_factory=dict, repr=False)

    def __enter__(self) -> "Book":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def sheet(self, title: str) -> Sheet:
        """The sheet of this exact title (parsed once); WorkbookError naming the part on damage."""
        if title not in self._cache:
            self._cache[title] = self.load(title)
        return self._cache[title]

    def find(self, name: str, normalise: Callable[[str], str]) -> str | None:
        """The title matching ``name`` after ``normalise`` (case, spaces, underscores, a
        trailing bracket), or None. Of several (Excel names a copied sheet 'Settings (2)'),
        the one spelled as ``name`` is it, whatever the tabs' order; without that one the
        read stops (WorkbookError): which copy holds the numbers is the user's to say."""
        wanted = normalise(name)
        found = [title for title in self.titles if normalise(title) == wanted]
        if len(found) <= 1:
            return found[0] if found else None
        exact = [title for title in found if title.strip().lower() == name.lower()]
        if len(exact) == 1:
            return exact[0]
        shown = ", ".join(repr(title) for title in found)
        raise WorkbookError(f"{self.path}: {len(found)} sheets read as '{name}' ({shown}); "
                            f"name the one to read '{name}' and rename or delete the others")


def unreadable(path, part: str, what: str, fix: str) -> WorkbookError:
    """One located error for a damaged file: ``path (part): what; fix``."""
    where = f"{path} ({part})" if part else f"{path}"
    return WorkbookError(f"{where}: {what}; {fix}")
