"""The sheet-writing helpers shared by the results writer and the batch summary.

Both lay out their sheets alike (:mod:`tolalloc.writer`, :mod:`tolalloc.batch`): a title in
row 1, an explanation in row 2, units and provenance in row 3 (:func:`heading`) and each
sheet's main table with its header in row :data:`HEADER_ROW` (:meth:`Book.table`), green
headers for what tolalloc writes, live formulas carrying a cached value (:class:`Formula`)
and native charts with visible axes (:func:`finish_chart`).

Text is data
------------
Every value goes into a cell through :func:`set_value` (:meth:`Book.put`, :meth:`Book.table`,
:func:`heading`, :func:`wrapped`): a :class:`Formula` is the tool's own formula; anything else
is data. openpyxl writes any ``str`` that begins with ``=`` as a formula (and ``#N/A`` and the
other error codes as errors), so a string from a user's file (an ID ``=HYPERLINK(...)``, a
supplier, an output unit, a file name) would become a live formula in the results. A ``str``
is therefore always a string cell, and one that begins with a character a spreadsheet reads
as the start of a formula when the cell is edited (:data:`FORMULA_TRIGGERS`, OWASP's list for
CSV injection) is also marked ``quotePrefix``, so Excel keeps it text after an edit.

Cost
----
Formats are shared: :meth:`Book.style` registers each combination of font, fill, alignment
and number format with the workbook once and copies its style record into every later cell
(setting ``cell.fill`` instead hashes the fill against the workbook's list every time, which
was most of the writer's own time on 20,000 rows). :func:`existing_cells` visits the cells a
sheet holds, never the whole used range: one stray cell at XFD1048576 makes openpyxl's
``iter_rows`` create 1.7e10 cells. A new cell is made with its shared style record directly
(:meth:`Book.put`), and :func:`tolalloc.workers.collector_paused` keeps Python's garbage
collector from visiting every cell object again and again while a large workbook is built.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from openpyxl.cell.cell import Cell, ILLEGAL_CHARACTERS_RE
from openpyxl.styles import Alignment, Font, PatternFill
from openpyxl.styles.cell_style import StyleArray
from openpyxl.utils import get_column_letter
from openpyxl.worksheet.worksheet import Worksheet

from .formatting import percent_format
from .template import HEADER_FONT, TITLE_FONT
from .xlsxio import CellKey

__all__ = ["HEADER_ROW", "FORMULA_TRIGGERS", "TableLocation", "Formula", "Styled", "Column",
           "Book", "set_value", "existing_cells", "release", "heading", "wrapped",
           "header_height", "finish_chart"]

#: header row (1-based) of the main table of every result sheet: pandas header=HEADER_ROW - 1
HEADER_ROW = 5
#: the last row and column of a worksheet (1048576, XFD), and the most characters in a cell
MAX_ROW, MAX_COLUMN, MAX_TEXT = 1_048_576, 16_384, 32_767

# --- styles ----------------------------------------------------------------------------------
# HEADER_FONT and TITLE_FONT are the template's (tolalloc.template), so outputs match inputs
OUTPUT_HEADER_FILL = PatternFill("solid", start_color="548235")   # green: written by tolalloc
OUTPUT_CELL_FILL = PatternFill("solid", start_color="E2EFDA")
TOP_FILL = PatternFill("solid", start_color="F8CBAD")             # orange: top contributors
LIMIT_FILL = PatternFill("solid", start_color="FFC7CE")           # red: at a process limit
LIVE_FILL = PatternFill("solid", start_color="FFF2CC")            # yellow: editable band cells
FORMULA_FONT = Font(bold=True, color="1F4E79")
NOTE_FONT = Font(italic=True, color="595959")
SECTION_FONT = Font(bold=True)
LIMIT_FONT = Font(color="9C0006")
HEADER_ALIGNMENT = Alignment(horizontal="center", vertical="center", wrap_text=True)

OUTPUT_FORMAT = "0.0000"     # output quantities [output unit]
SHARE_FORMAT = "0.0%"
YIELD_FORMAT = percent_format(None)  # a share's format where its value is not known
FACTOR_FORMAT = "0.0000"
DATE_FORMAT = "yyyy-mm-dd hh:mm:ss"


@dataclass(frozen=True)
class TableLocation:
    """Where one table of a result sheet lies, for pandas or a person.

    header_row, first_column : 1-based; columns : the header texts; rows : data rows
    """

    sheet: str
    name: str
    header_row: int
    first_column: int
    columns: tuple[str, ...]
    rows: int

    def read_excel_arguments(self) -> dict:
        """Keyword arguments of :func:`pandas.read_excel` that read exactly this table (the
        engine named: pandas 3 warns that its default xlsx reader will change)."""
        first = self.first_column - 1
        return dict(engine="openpyxl", sheet_name=self.sheet, header=self.header_row - 1, nrows=self.rows,
                    usecols=list(range(first, first + len(self.columns))))


@dataclass(frozen=True)
class Formula:
    """A formula of the tool's own (text beginning with '=') and its cached value."""

    text: str
    cached: object


@dataclass(frozen=True)
class Styled:
    """A table value with formats of its own (each None: the column's)."""

    value: object
    number_format: str | None = None
    font: Font | None = None
    fill: PatternFill | None = None


@dataclass(frozen=True)
class Column:
    """One column of a table: header text, width [characters], number format (None: General),
    and the font and fill of its data cells (None: none)."""

    header: str
    width: float = 12.0
    number_format: str | None = None
    font: Font | None = None
    fill: PatternFill | None = None


#: first characters that make a spreadsheet read typed text as a formula (OWASP, "CSV
#: injection"): text that begins with one is kept text even when a user edits the cell
FORMULA_TRIGGERS = ("=", "+", "-", "@", "\t", "\r")


def set_value(cell: Cell, value) -> Cell:
    """Put ``value`` into ``cell``: a :class:`Formula` as a formula, anything else as data.

    A ``str`` is always a string cell, whatever it begins with (module docstring); characters
    a worksheet cannot hold (control characters) become U+FFFD instead of failing the write,
    and text beyond a cell's 32,767 characters is cut, as openpyxl does.
    """
    kind = type(value)
    if kind is float or kind is int:  # the common case first; bool is not int here
        cell._value = value
        cell.data_type = "n"
    elif isinstance(value, str):
        if kind is not str:
            value = str(value)
        if len(value) > MAX_TEXT or ILLEGAL_CHARACTERS_RE.search(value) is not None:
            value = ILLEGAL_CHARACTERS_RE.sub("\ufffd", value[:MAX_TEXT])
        cell._value = value
        cell.data_type = "s"
        if value.startswith(FORMULA_TRIGGERS):
            cell.quotePrefix = True
    elif kind is Formula:
        if not value.text.startswith("="):
            raise ValueError(f"a Formula's text begins with '=': {value.text!r}")
        cell._value = value.text
        cell.data_type = "f"
    else:
        cell.value = value
    return cell


def existing_cells(ws: Worksheet) -> Iterable[Cell]:
    """The cells ``ws`` holds (as loaded or written), in no particular order.

    openpyxl's ``iter_rows`` and ``ws[1]`` create every cell of the used range, so the cost
    of those follows the farthest cell, not the cells there are; this does not.
    """
    return ws._cells.values()


def release(workbook) -> None:
    """Drop ``workbook``'s cells, once it is saved, so that reference counting frees them now.

    Each cell refers to its sheet and the sheet to the cell, so without this the cells wait
    for a full collection, which visits every object (0.8 s after writing 20,000 rows).
    """
    for ws in workbook.worksheets:
        ws._cells.clear()


class Book:
    """What is written into a workbook, collected as we go: cached values, tables, live cells,
    and the shared formats (:meth:`style`). One Book per workbook."""

    def __init__(self):
        self.cached: dict[CellKey, object] = {}
        self.tables: list[TableLocation] = []
        self.live: dict[str, CellKey] = {}
        #: (sheet, column letter) -> width [characters] set by a table of this book
        self.widths: dict[tuple[str, str], float] = {}
        #: (the cell's style record, number format, id of font, fill, alignment) ->
        #: (the resulting style record, the objects, kept alive so their ids stay theirs)
        self._styles: dict[tuple, tuple] = {}

    def put(self, ws: Worksheet, row: int, column: int, value, number_format: str | None = None,
            *, font: Font | None = None, fill: PatternFill | None = None,
            alignment: Alignment | None = None) -> Cell:
        """Write ``value`` (data, or a :class:`Formula` whose cached value is recorded) with
        the formats given; return the cell."""
        if type(value) is Styled:
            number_format = value.number_format or number_format
            font, fill = value.font or font, value.fill or fill
            value = value.value
        formatted = (number_format is not None or font is not None or fill is not None
                     or alignment is not None)
        cells = ws._cells
        cell = cells.get((row, column))
        if cell is None:  # a new cell takes its formats' shared record directly
            if not 0 < row <= MAX_ROW or not 0 < column <= MAX_COLUMN:
                raise ValueError(f"cell ({row}, {column}) is outside a worksheet")
            cell = Cell(ws, row=row, column=column, style_array=self._record(
                ws, number_format, font, fill, alignment) if formatted else None)
            cells[(row, column)] = cell
            if row > ws._current_row:
                ws._current_row = row
            set_value(cell, value)
        else:
            set_value(cell, value)
            if formatted:
                self.style(cell, number_format=number_format, font=font, fill=fill,
                           alignment=alignment)
        if type(value) is Formula:
            self.cached[(ws.title, cell.coordinate)] = value.cached
        return cell

    def _record(self, ws: Worksheet, number_format, font, fill, alignment) -> StyleArray:
        """The style record of a new cell with these formats (registered once)."""
        key = (None, number_format, id(font), id(fill), id(alignment))
        known = self._styles.get(key)
        if known is None:
            self.style(Cell(ws), number_format=number_format, font=font, fill=fill,
                       alignment=alignment)
            known = self._styles[key]
        return known[0]

    def style(self, cell: Cell, *, number_format: str | None = None, font: Font | None = None,
              fill: PatternFill | None = None, alignment: Alignment | None = None) -> Cell:
        """Give ``cell`` these formats (None: keep the cell's own), registering each
        combination with the workbook once."""
        own = cell._style
        key = (None if own is None or not any(own) else tuple(own), number_format, id(font),
               id(fill), id(alignment))
        known = self._styles.get(key)
        if known is None:
            if number_format:
                cell.number_format = number_format
            if font is not None:
                cell.font = font
            if fill is not None:
                cell.fill = fill
            if alignment is not None:
                cell.alignment = alignment
            self._styles[key] = (StyleArray(cell._style), font, fill, alignment)
        else:
            cell._style = StyleArray(known[0])
        return cell

    def table(self, ws: Worksheet, name: str, top: int, left: int, columns: Sequence[Column],
              rows: Sequence[Sequence], *, keep_wider: bool = True) -> TableLocation:
        """Write a header row at ``top`` and ``rows`` below it; set the column widths.

        A value may be :class:`Styled` (its own formats) or None (no cell written).
        keep_wider : a column that an earlier table of this book on ``ws`` made wider keeps
            that width (tables that share columns); False sets each column to the table's
            width. Any other width is replaced by the table's: openpyxl gives every column it
            has not seen the default 13, which would widen narrower columns. The writer uses
            tables on its own result sheets only, never on the user's sheets.
        """
        for offset, column in enumerate(columns):
            self.put(ws, top, left + offset, column.header, font=HEADER_FONT,
                     fill=OUTPUT_HEADER_FILL, alignment=HEADER_ALIGNMENT)
            letter = get_column_letter(left + offset)
            earlier = self.widths.get((ws.title, letter), 0.0) if keep_wider else 0.0
            width = max(column.width, earlier)
            ws.column_dimensions[letter].width = width
            self.widths[(ws.title, letter)] = width
        if top + len(rows) > MAX_ROW or left + len(columns) - 1 > MAX_COLUMN:
            raise ValueError(f"table {name!r} does not fit on a worksheet")
        formats = []
        for offset, c in enumerate(columns):
            number_format = c.number_format if c.number_format != "General" else None
            formatted = number_format is not None or c.font is not None or c.fill is not None
            formats.append((left + offset, number_format, c.font, c.fill,
                            self._record(ws, number_format, c.font, c.fill, None)
                            if formatted else None))
        # the put of a new cell, inlined: most of a large table's cells take this path
        cells, cached, title = ws._cells, self.cached, ws.title
        for r, values in enumerate(rows, start=top + 1):
            for (column, number_format, font, fill, record), value in zip(formats, values):
                if value is None:
                    continue
                if type(value) is Styled or (r, column) in cells:
                    self.put(ws, r, column, value, number_format, font=font, fill=fill)
                    continue
                cell = Cell(ws, row=r, column=column, style_array=record)
                cells[(r, column)] = cell
                set_value(cell, value)
                if type(value) is Formula:
                    cached[(title, cell.coordinate)] = value.cached
        ws._current_row = max(ws._current_row, top + len(rows))
        header_height(ws, top, columns)
        location = TableLocation(ws.title, name, top, left, tuple(c.header for c in columns),
                                 len(rows))
        self.tables.append(location)
        return location


def heading(ws: Worksheet, title: str, explanation: str, provenance: str,
            span: int = 8, *, title_font: Font = TITLE_FONT,
            title_fill: PatternFill | None = None) -> None:
    """Title (row 1), explanation (row 2) and provenance (row 3), wrapped over ``span`` columns;
    landscape pages one page wide."""
    if title_fill is None:
        cell = set_value(ws.cell(row=1, column=1), title)
        cell.font = title_font
    else:  # a title that is a statement (the verdict): filled and wrapped over the span
        wrapped(ws, 1, 1, span, title, title_font, per_character=1.4)
        ws.cell(row=1, column=1).fill = title_fill
    for row, text in ((2, explanation), (3, provenance)):
        wrapped(ws, row, 1, span, text, NOTE_FONT)
    ws.freeze_panes = f"A{HEADER_ROW + 1}"
    ws.page_setup.orientation = "landscape"
    ws.page_setup.fitToWidth = 1
    ws.page_setup.fitToHeight = 0
    ws.sheet_properties.pageSetUpPr.fitToPage = True
    ws.print_title_rows = f"{HEADER_ROW}:{HEADER_ROW}"


def wrapped(ws: Worksheet, row: int, column: int, span: int, text: str, font=None, *,
            per_character: float = 1.1) -> None:
    """Text merged over ``span`` columns from ``column``, wrapped, its row tall enough.

    per_character : units of column width one character takes (about 1.1 in the 11 pt body
        font, 1.4 in the 14 pt title font)
    """
    cell = set_value(ws.cell(row=row, column=column), text)
    if font is not None:
        cell.font = font
    cell.alignment = Alignment(wrap_text=True, vertical="top")
    if span > 1:
        ws.merge_cells(start_row=row, start_column=column, end_row=row,
                       end_column=column + span - 1)
    # 11 for a column without a width
    widths = [ws.column_dimensions[get_column_letter(c)].width or 11
              for c in range(column, column + span)]
    lines = max(1, math.ceil(len(text) * per_character / max(sum(widths), 1)))
    size = (font.sz or 11) if font is not None else 11
    ws.row_dimensions[row].height = max(15.0, 13.5 * lines * max(size, 11) / 11)


def header_height(ws: Worksheet, row: int, columns: Sequence[Column]) -> None:
    """Make a header row tall enough for its wrapped headers."""
    lines = max(math.ceil(len(c.header) / max(c.width, 1)) for c in columns)
    if lines > 1:
        ws.row_dimensions[row].height = max(ws.row_dimensions[row].height or 15, 14.0 * lines)


def finish_chart(chart, width: float = 18.0, height: float = 9.0) -> None:
    """Size [cm] and visible axes (openpyxl 3.1 hides them by default in new Excel)."""
    chart.width, chart.height = width, height
    chart.x_axis.delete = False
    chart.y_axis.delete = False
    chart.legend.position = "b"
