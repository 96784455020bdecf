"""The contributors table: found (the Contributors sheet or the one sheet that holds a
table, a column mapping), its hidden rows and columns, what it says about itself (notes and
warnings), its columns' units, its rows read (:mod:`.rows`) and the checks across them."""
from __future__ import annotations

import csv
import dataclasses
import math
import re
from dataclasses import dataclass
from pathlib import Path

from .. import rv
from ..errors import WorkbookError, did_you_mean
from ..iotools import Book, Sheet, read_regular
from ..iotools.cells import split_reference
from ..iotools.xlsx import ExcelError, Unreadable
from ..layout import BAND_SOURCES, Table, find_table, header_hint
from ..schema import (CONTRIBUTORS_SHEET, CORRELATION_SHEET, HEADER_VOCABULARY, OUTPUT_KEYS,
                      OUTPUTS_SHEET, PROFILE_TARGET_SHEET, RARE_YIELD_SHEET, SETTINGS_SHEET,
                      SOBOL_SHEET, header_key, normalise)
from ..stack import Contributor
from ..units import LENGTH_UNITS, length_unit
from ..values import NotANumber, parse_number
from .cells import ReadContext, observe_convention, short_list
from .bands import PERCENT
from .rows import RowReader
from .settings import ReadOptions


#: the sheet that maps a supplier's headers onto tolalloc's columns
COLUMNS_SHEET = "Columns"

#: sheets tolalloc writes into a results copy: never the input table
_RESULT_SHEETS = {"summary", "allocation", "yield", "sensitivity", "profile", "instructions",
                  normalise(RARE_YIELD_SHEET), normalise(SOBOL_SHEET),
                  normalise(COLUMNS_SHEET), normalise(PROFILE_TARGET_SHEET),
                  normalise(CORRELATION_SHEET)}


def _table_sheet(book: Book, ctx: ReadContext, mapping,
                 outputs: tuple[str, ...] = ()) -> tuple[Sheet | None, Table | None]:
    """The Contributors sheet, or the one sheet that holds a contributors table (never the
    Outputs sheet); ``outputs`` the Outputs sheet's names (tolalloc.layout.find_table)."""
    title = book.find(CONTRIBUTORS_SHEET, normalise)
    if title is not None:
        sheet = book.sheet(title)
        if sheet.hidden:
            others = [t for t in book.titles if t != title and not book.sheet(t).hidden
                      and normalise(t) not in _RESULT_SHEETS and find_table(
                          book.sheet(t), mapping, outputs) is not None]
            ctx.warnings.append(
                f"{title}: the sheet is hidden, and its table is the one read (a person opening "
                "the workbook does not see it)" + (
                    f"; the visible {', '.join(repr(t) for t in others)} also "
                    f"{'holds' if len(others) == 1 else 'hold'} a contributors table, not read"
                    if others else "") + f"; unhide '{title}' to check it, or delete it")
        return sheet, find_table(sheet, mapping, outputs)
    candidates = []
    for title in book.titles:
        if normalise(title) in _RESULT_SHEETS or normalise(title) in (
                normalise(SETTINGS_SHEET), normalise(OUTPUTS_SHEET)):
            continue
        sheet = book.sheet(title)
        table = find_table(sheet, mapping, outputs)
        if table is not None:
            candidates.append((sheet, table))
    if len(candidates) == 1:
        sheet, table = candidates[0]
        ctx.note(sheet.title, f"no sheet is named '{CONTRIBUTORS_SHEET}'; the contributors table "
                 f"is the one on this sheet")
        return candidates[0]
    if len(candidates) > 1:
        names = ", ".join(f"'{s.title}'" for s, _ in candidates)
        ctx.problems.append(f"{book.path}: several sheets hold a contributors table ({names}); "
                            f"rename the one to use to '{CONTRIBUTORS_SHEET}'")
        return None, None
    hint = header_hint([book.sheet(t) for t in book.titles if normalise(t) not in _RESULT_SHEETS
                        and normalise(t) != normalise(SETTINGS_SHEET)])
    ctx.problems.append(f"{Path(str(book.path)).name}: no sheet holds a contributors table (found: "
                        f"{', '.join(repr(t) for t in book.titles)}); "
                        + (f"{hint}; " if hint else "no sheet has a header row; ")
                        + "a contributors table needs a header row with an ID (ID, Item, Pos., "
                        "Balloon) and a band (Lower/Upper, Tol +/Tol -, Min/Max or Tolerance): "
                        f"rename the headers or map them in a '{COLUMNS_SHEET}' sheet (their "
                        "header, our column)")
    return None, None


def _column_mapping(book: Book, ctx: ReadContext, options: ReadOptions) -> dict:
    """header key -> column spec from a ``Columns`` sheet and/or a ``--columns`` file."""
    pairs: list[tuple[str, str, str]] = []  # (their header, ours, where)
    title = book.find(COLUMNS_SHEET, normalise)
    if title is not None:
        sheet = book.sheet(title)
        rows = sheet.row_numbers()
        for r in rows[1:] if rows else []:  # the first row is the sheet's own header
            cells = [sheet.rows[r][c] for c in sorted(sheet.rows[r])]
            texts = [(c.text, c) for c in cells if not c.blank]
            if len(texts) >= 2:
                pairs.append((texts[0][0], texts[1][0], texts[1][1].ref))
    if options.columns is not None:
        try:
            text = read_regular(options.columns).decode("utf-8-sig")
        except UnicodeDecodeError as error:
            raise WorkbookError(f"{options.columns}: the column mapping cannot be read ({error}); "
                                "give a text file with one 'their header, our column' per "
                                "line") from None
        for number, line in enumerate(text.splitlines(), start=1):
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            fields = next(csv.reader([line.replace("=", ",", 1) if "," not in line else line]))
            if len(fields) < 2:
                ctx.add(f"{options.columns}:{number}", f"{line.strip()!r} is not a mapping; write "
                        "'their header, our column' (e.g. 'Toleranz oben, Upper')")
                continue
            pairs.append((fields[0].strip(), fields[1].strip(), f"{options.columns}:{number}"))
    mapping = {}
    ours = {header_key(c.header)[0]: c for c in HEADER_VOCABULARY.values()}
    for theirs, target, where in pairs:
        spec = ours.get(header_key(target)[0]) or HEADER_VOCABULARY.get(header_key(target)[0])
        if spec is None:
            choices = sorted({c.header for c in HEADER_VOCABULARY.values()})
            ctx.add(where, f"'{target}' is not a tolalloc column{did_you_mean(target, choices)}; "
                    f"use one of {', '.join(choices)}")
            continue
        mapping[header_key(theirs)[0]] = spec
    return mapping


def locate_table(book: Book, ctx: ReadContext, options: ReadOptions,
                 outputs: tuple[str, ...] = ()) -> Table | None:
    """The contributors table (columns mapped, the sheet observed for stray content), or
    None with the reason in ``ctx``; ``outputs``: the Outputs sheet's names."""
    mapping = _column_mapping(book, ctx, options)
    sheet, table = _table_sheet(book, ctx, mapping, outputs)
    if sheet is not None:
        observe_convention(ctx, sheet)
    if sheet is not None and table is None:
        hint = header_hint([sheet])
        ctx.add(sheet.title, "no header row found in the first rows: expected a row with an ID "
                "(ID, Item, Balloon, Char. No.) and a band (Lower/Upper, Tol +/Tol -, Min/Max or "
                f"Tolerance){'; ' + hint if hint else ''}; rename the headers or map them in a "
                f"'{COLUMNS_SHEET}' sheet (their header, our column)")
    return table


def apply_hidden(table: Table, ctx: ReadContext) -> None:
    """Hidden rows and columns of the table: left out or counted as hidden_rows /
    hidden_columns say (default: left out, the table as a person sees it), named in a
    warning either way with the setting that reads them the other way."""
    sheet, title = table.sheet, table.sheet.title
    if not sheet.visibility:
        return  # the format does not say what is hidden: the book's note says so
    named = table.columns.get("id") or table.columns.get("description")
    hidden = [r for r in table.rows if r in sheet.hidden_rows]
    if hidden:
        choice, where = ctx.hidden["hidden_rows"]
        setting = f"hidden_rows = {choice}" + (f" at {where}" if where else "")
        shown = short_list([f"{title}!{named.letter}{r} ({sheet.cell(r, named.index).text!r})"
                              for r in hidden])
        them = "them" if len(hidden) > 1 else "it"
        count = f"{len(hidden)} hidden row{'s' if len(hidden) > 1 else ''}"
        filtered = ""
        if sheet.autofilter:
            try:
                first, _, last = sheet.autofilter.partition(":")
                top, bottom = split_reference(first)[0], split_reference(last or first)[0]
            except ValueError:
                top = bottom = 0
            if any(top < r <= bottom for r in hidden):
                filtered = f", filtered out by the autofilter on {title}!{sheet.autofilter},"
        if choice == "exclude":
            table.rows = [r for r in table.rows if r not in hidden]
            ctx.left_out += [(r, "a hidden row") for r in hidden]
            ctx.warnings.append(f"{title}: {count}{filtered} left out: {shown} ({setting}: the "
                                "table as a person sees it, as Excel's SUBTOTAL(109) adds it; "
                                f"SUM would count {them}); set hidden_rows to include to count "
                                f"{them}")
        else:
            ctx.warnings.append(f"{title}: {count}{filtered} counted: {shown} ({setting}, as "
                                f"Excel's SUM adds {them}; the sheet does not show {them}); set "
                                f"hidden_rows to exclude to leave {them} out")
    columns = [(name, c) for name, c in table.columns.items() if c.index in sheet.hidden_columns]
    if not columns:
        return
    choice, where = ctx.hidden["hidden_columns"]
    setting = f"hidden_columns = {choice}" + (f" at {where}" if where else "")
    shown = short_list([f"'{c.label}' ({c.header.ref}, {c.spec.header})" for _, c in columns])
    them = "them" if len(columns) > 1 else "it"
    count = f"{len(columns)} hidden column{'s' if len(columns) > 1 else ''}"
    if choice == "include":
        ctx.warnings.append(f"{title}: {count} read: {shown} ({setting}; the sheet does not show "
                            f"{them}); set hidden_columns to exclude to leave {them} out")
        return
    for name, _ in columns:
        del table.columns[name]
    ctx.warnings.append(f"{title}: {count} not read: {shown} ({setting}: the table as a person "
                        f"sees it); set hidden_columns to include to read {them}")
    if not ("id" in table.columns or "description" in table.columns) or not any(
            all(f in table.columns for f in source) for source in BAND_SOURCES):
        ctx.add(columns[0][1].header.ref, "without its hidden columns the table has no ID or no "
                "band; unhide the columns or set hidden_columns to include")
        table.rows = []


def _number_column(table: Table, column: int, ctx: ReadContext) -> bool:
    """Whether a column holds a number in any contributor row (typed, or as text)."""
    for row in table.rows:
        cell = table.sheet.cell(row, column)
        if isinstance(cell.value, bool) or cell.empty:
            continue
        if isinstance(cell.value, (int, float)):
            return True
        if isinstance(cell.value, str) and not isinstance(cell.value, (ExcelError, Unreadable)):
            try:
                parse_number(cell.value, convention=ctx.convention)
            except NotANumber:
                continue
            return True
    return False


def table_notes(table: Table, ctx: ReadContext) -> None:
    title = table.sheet.title
    if table.header_rows != (1, 1) or table.rows and min(table.rows) != table.header_rows[1] + 1:
        ctx.note(title, f"the table is at {table.location}")
    ctx.note(title, "columns read: " + "; ".join(table.describe_mapping()))
    for ref, problem in table.problems:
        ctx.add(ref, problem)
    for label, ref, taken in table.duplicates:
        ctx.warnings.append(f"{ref}: the column '{label}' means the same as '{taken}' (the first "
                            "one is read); delete or rename one")
    for label, ref, like in table.near_misses:
        ctx.warnings.append(f"{ref}: the column '{label}' looks like '{like}' but is not one of "
                            f"its spellings, so it is not read; rename it to '{like}' or map it in "
                            f"a '{COLUMNS_SHEET}' sheet")
    near = {ref for _, ref, _ in table.near_misses}
    unknown, own = [], []
    for label, ref in table.unknown:
        if ref in near:
            continue
        if normalise(label) in OUTPUT_KEYS:
            own.append(f"'{label}' ({ref.split('!')[-1]})")
        elif _number_column(table, split_reference(ref.split("!")[-1])[1], ctx):
            ctx.warnings.append(f"{ref}: the column '{label}' holds numbers but is not a column "
                                "tolalloc reads, so they change nothing; if they count or scale "
                                f"the rows (a quantity, a sensitivity), rename the header or map "
                                f"it in a '{COLUMNS_SHEET}' sheet")
        else:
            unknown.append(f"'{label}' ({ref.split('!')[-1]})")
    if unknown:
        ctx.note(title, f"columns not used by tolalloc (kept as they are): {', '.join(unknown)}")
    if own:
        ctx.note(title, f"tolalloc's result columns of an earlier run (not read; the next run "
                        f"replaces them): {', '.join(own)}")
    for ref, why in table.skipped:
        ctx.warnings.append(f"{ref}: skipped: {why}")
    for ref, label in table.suspects:
        ctx.warnings.append(f"{ref}: '{label}' reads like a total but sits among the "
                            "contributors with a band of its own: read as a contributor; if it "
                            "is a subtotal of the rows above, delete it or make its cells "
                            "formulas over them")


#: the columns whose values may be percentages of the nominal
_PERCENT_FIELDS = ("lower", "upper", "tol_minus", "tol_plus", "tolerance")


def _header_units(table: Table, ctx: ReadContext) -> dict[str, str]:
    units = {}
    for name, column in table.columns.items():
        if column.spec.kind not in ("length", "size", "tolerance") or not column.bracket:
            continue
        if column.bracket in ("row unit", "±", "+/-"):
            continue
        if column.bracket == PERCENT:
            if name in _PERCENT_FIELDS:
                ctx.note(column.header.ref, f"'{column.label}' is in %: each value is a "
                         "percentage of the row's Nominal (0.5 on a nominal of 20 mm is 0.1 mm)")
                units[name] = PERCENT
            else:
                ctx.add(column.header.ref, f"'{column.label}' is in %, but only a band column "
                        "(Lower, Upper, Tol +, Tol -, Tolerance) can be a percentage of the "
                        "nominal; give it in mm, um, in or mil")
                units[name] = None
            continue
        found = length_unit(column.bracket)
        if found is None:
            ctx.add(column.header.ref, f"the unit '{column.bracket}' in the header is not a length "
                    "unit; use mm, um, in or mil, or give the unit per row in the Unit column")
        units[name] = found  # None: the column is not read (its problem is said once)
    return units


def _sensitivity_factor(table: Table, output_unit: str, model: str, ctx: ReadContext
                        ) -> float | None:
    """Internal sensitivity [output unit per mm] per unit of the sheet's Sensitivity value."""
    column = table.columns.get("sensitivity")
    bracket = column.bracket if column is not None else None
    out_mm = LENGTH_UNITS.get(output_unit) if model == "linear" else None
    if not bracket or bracket in ("1", "-", "") or bracket.lower() in ("mm/mm", "in/in", "um/um"):
        if bracket and out_mm is None and bracket.lower() != "1":
            ctx.add(column.header.ref, f"'{bracket}' makes the sensitivity a length ratio, but the "
                    f"output is in {output_unit}; write the sensitivity's unit as "
                    f"{output_unit}/mm")
            return None
        return 1.0 / out_mm if out_mm else 1.0
    numerator, _, denominator = bracket.partition("/")
    per = length_unit(denominator) if denominator else None
    if per is None:
        ctx.add(column.header.ref, f"the unit '{bracket}' of the sensitivity is not 'output unit "
                f"per length' (e.g. {output_unit}/mm); correct the header")
        return None
    top = length_unit(numerator)
    if top is not None and out_mm:
        return LENGTH_UNITS[top] / out_mm / LENGTH_UNITS[per]
    if numerator.strip().lower() != output_unit.lower():
        ctx.add(column.header.ref, f"the sensitivity is given in {bracket} but the output is in "
                f"{output_unit}; write it in {output_unit}/{denominator}")
        return None
    return 1.0 / LENGTH_UNITS[per]


def _listed(items: list[str]) -> str:
    """The first 8 of ``items`` (IDs, cells) as a warning or note lists them, '...' for more."""
    return ", ".join(items[:8]) + (" ..." if len(items) > 8 else "")


def _minus_convention(table: Table, ctx: ReadContext) -> bool:
    """Whether a 'Tol -' column holds amounts below nominal (no value has a minus sign):
    then 0.02 means -0.02. Said in the notes; a column with signs is read as signed."""
    column = table.columns.get("tol_minus")
    if column is None:
        return False
    signs, unsigned = [], []  # unsigned: the cells of the values above 0
    for row in table.rows:
        cell = table.sheet.cell(row, column.index)
        if cell.empty or not isinstance(cell.value, (int, float, str)) or isinstance(cell.value, bool):
            continue
        try:
            value = (float(cell.value) if isinstance(cell.value, (int, float))
                     else parse_number(str(cell.value), convention=ctx.convention).value)
        except NotANumber:
            continue
        if value != 0:
            signs.append(value < 0)
        if value > 0:
            unsigned.append(cell.coordinate)
    if signs and not any(signs):
        ctx.note(column.header.ref, f"'{column.label}' has no minus signs: read as amounts below "
                 "nominal (0.02 is a deviation of -0.02); write the minus sign to say otherwise")
        return True
    if any(signs) and not all(signs):
        shown = _listed(unsigned)
        ctx.warnings.append(f"{column.header.ref}: '{column.label}' mixes values with and without "
                            "a minus sign; they are read as signed deviations (a positive value "
                            f"sits above nominal): check the rows without a sign ({shown})")
    return False


#: a unit legend above the table: 'All tolerances in µm', 'Dimensions in mm'
_LEGEND = re.compile(
    r"^\W*(?:all\s+)?(?P<what>tolerances?|deviations?|dimensions?|values?|lengths?|sizes?|"
    r"measurements?)\s+(?:are\s+)?(?:(?:given|stated|shown|listed)\s+)?in\s+(?P<unit>\S+?)"
    r"[\s.)\]]*$", re.IGNORECASE)


def _unit_legend(table: Table, sheet_unit: str, ctx: ReadContext) -> None:
    """``ctx.legend``: field -> unit for the columns whose header gives no unit, from a legend
    above the table ('All tolerances in µm': the deviation columns; 'All dimensions in mm':
    every length column), said in a warning when it differs from the sheet's unit."""
    ctx.legend = {}
    legends = []  # (cell, what it says, unit, deviations only)
    for row in table.sheet.row_numbers():
        if row >= table.header_rows[0]:
            break
        for cell in table.sheet.rows[row].values():
            match = _LEGEND.match(cell.text) if isinstance(cell.value, str) else None
            unit = length_unit(match.group("unit")) if match else None
            if unit is not None:
                legends.append((cell, repr(cell.text), unit, match.group("what").lower()
                                .startswith(("tolerance", "deviation"))))
    if ctx.title_unit is not None:
        cell, label = ctx.title_unit
        unit = length_unit(cell.text)
        if unit is not None:
            legends.append((cell, f"the title block's {label!r} = {cell.text!r}", unit, False))
        else:
            ctx.warnings.append(f"{cell.ref}: the title block's {label!r} = {cell.text!r} is "
                                "not a length unit (mm, um, in, mil), so it is not read")
    for cell, said, unit, deviations in legends:
        kinds = ("length", "tolerance") if deviations else ("length", "size", "tolerance")
        taken = [(name, column) for name, column in sorted(
            table.columns.items(), key=lambda item: item[1].index)
            if column.spec.kind in kinds and not column.bracket and name not in ctx.legend]
        if not taken:
            continue
        ctx.legend.update((name, unit) for name, _ in taken)
        headers = ", ".join(f"'{column.label}'" for _, column in taken)
        text = f"{said} is read as the unit of {headers} (their headers give none): {unit}"
        if unit != sheet_unit:
            ctx.warnings.append(f"{cell.ref}: {text}, not the sheet's {sheet_unit}; a unit "
                                "in a header (Lower [mm]) or a row's Unit says otherwise")
        else:
            ctx.note(cell.ref, text)


def read_contributors(table: Table, model: str, sheet_unit: str, output_unit: str,
                       convention: str, ctx: ReadContext, rows_only: bool = False,
                       outputs: bool = False) -> list[Contributor]:
    header_units = _header_units(table, ctx)
    _unit_legend(table, sheet_unit, ctx)
    factor = _sensitivity_factor(table, output_unit, model, ctx)
    magnitudes = _minus_convention(table, ctx)
    reader = RowReader(table, model, sheet_unit, header_units, factor, magnitudes, ctx)
    reader.rows_only = rows_only
    reader.outputs = outputs
    contributors = []
    for row in table.rows:
        contributor = reader.read(row)
        if contributor is not None:
            contributors.append(contributor)
    if reader.uniform:
        where = (table.columns["distribution"].header.ref if "distribution" in table.columns
                 else table.sheet.title)
        shown = _listed(reader.uniform)
        ctx.note(where, f"{len(reader.uniform)} row{'s' if len(reader.uniform) > 1 else ''} "
                 f"without a Distribution ({shown}) read as uniform, the default")
    if reader.limits_near_zero:
        refs = reader.limits_near_zero
        shown = _listed(refs)
        header = table.columns["min_limit"].header.ref
        ctx.warnings.append(f"{header}: {len(refs)} row{'s' if len(refs) > 1 else ''} ({shown}) "
                            "give Min / Max limits near 0, less than half their Nominal: read "
                            "as absolute sizes, as the columns say (the band is Min - Nominal "
                            ".. Max - Nominal, a part of about 0 size); if they are deviations, "
                            "put them under Lower / Upper")
    for row_unit, refs in reader.nominal_in_sheet_unit.items():
        shown = _listed([ref.split("!")[-1] for ref in refs])
        header = table.columns["nominal"].header.ref
        ctx.warnings.append(f"{header}: {len(refs)} row{'s' if len(refs) > 1 else ''} with Unit "
                            f"{row_unit} ({shown}): the Unit applies to the deviations; "
                            f"{'their Nominals are' if len(refs) > 1 else 'its Nominal is'} read "
                            f"in {sheet_unit} (the sheet's length unit); write 'Nominal "
                            f"[{row_unit}]' or set length_unit if {'they are' if len(refs) > 1 else 'it is'} "
                            f"in {row_unit} too")
    for name, refs in sorted(reader.percent_cells.items(), key=lambda i: table.columns[i[0]].index):
        column = table.columns[name]
        shown = _listed([ref.split("!")[-1] for ref in refs])
        ctx.warnings.append(f"{column.header.ref}: {len(refs)} cell{'s' if len(refs) > 1 else ''} "
                            f"of '{column.label}' ({shown}) {'are' if len(refs) > 1 else 'is'} "
                            "formatted as a percentage: read as a percentage of the row's Nominal "
                            "(a cell showing 0.5% on a nominal of 20 mm is 0.1 mm); format the "
                            "cells as numbers if they hold lengths")
    if not table.rows and not any(p.startswith(f"{table.sheet.title}!") for p in ctx.problems):
        ctx.add(table.sheet.title, "the table has no contributors; add one row per error source "
                "below the header (ID, Lower, Upper)")
    if ctx.problems:
        return contributors
    contributors = _band_convention(contributors, table, convention, ctx)
    _cross_checks(contributors, table, model, output_unit, ctx)
    return _copies(contributors, reader, ctx)


def _copies(contributors: list[Contributor], reader: "RowReader", ctx: ReadContext):
    """Each row of Qty n as n contributors: n independent identical parts in the chain, so
    the nominal counts n times, the worst-case band n times and the variance n times (one
    part's deviation taken n times would be n times its band and n^2 its variance)."""
    taken = {c.id.casefold() for c in contributors}
    found = []
    for c in contributors:
        n, where = reader.quantities.get(c.row, (1, None))
        if n == 1:
            found.append(c)
            continue
        ids = [f"{c.id} ({k} of {n})" for k in range(1, n + 1)]
        clash = next((i for i in ids if i.casefold() in taken), None)
        if clash is not None:
            ctx.add(where, f"Qty {n} makes '{c.id}' the rows {ids[0]!r} .. {ids[-1]!r}, but "
                    f"'{clash}' is the ID of another row; rename one of them")
            continue
        taken.update(i.casefold() for i in ids)
        ctx.note(where, f"Qty {n}: '{c.id}' is {n} independent identical parts in the chain, "
                 f"read as the rows {ids[0]!r} .. {ids[-1]!r}: nominal x {n}, worst-case band x "
                 f"{n}, variance x {n} (the RSS band x sqrt({n}))")
        found += [dataclasses.replace(c, id=i) for i in ids]
    return found


#: a band this many times the typical band of a known RV contributor is probably in um
TYPICAL_FACTOR = 30.0


def _looks_like_limits(c: Contributor) -> bool:
    """A band that reads as absolute sizes around its nominal (59.95 / 60.05 around 60)."""
    nominal = c.nominal
    if not nominal:
        return False
    return (min(abs(c.lower), abs(c.upper)) > 0.5 * abs(nominal)
            and c.lower <= nominal <= c.upper)


def _band_convention(contributors, table: Table, convention: str, ctx: ReadContext):
    """Apply band_convention: 'limits' subtracts the nominal; 'auto' does so when every row
    with a nominal reads as limits, and warns naming the rows when some do."""
    if "lower" not in table.columns:
        return contributors
    sheet = table.sheet.title
    lower_letter = table.columns["lower"].letter
    if convention == "limits":
        ctx.note(sheet, "band_convention = limits: Lower and Upper are absolute sizes; the bands "
                 "are Lower - Nominal and Upper - Nominal")
        return [dataclasses.replace(c, lower=c.lower - c.nominal, upper=c.upper - c.nominal)
                for c in contributors]
    if convention == "deviation":
        return contributors
    with_nominal = [c for c in contributors if c.nominal]
    limits = [c for c in with_nominal if _looks_like_limits(c)]
    if limits and len(limits) == len(with_nominal):
        ctx.warnings.append(f"{sheet}: every row with a Nominal has Lower and Upper around it "
                            f"({', '.join(c.id for c in limits[:5])}"
                            f"{' ...' if len(limits) > 5 else ''}): read as absolute sizes, the "
                            "bands are Lower - Nominal and Upper - Nominal; set band_convention "
                            "to deviation if they really are deviations")
        return [dataclasses.replace(c, lower=c.lower - c.nominal, upper=c.upper - c.nominal)
                if _looks_like_limits(c) else c for c in contributors]
    if limits:
        rows = ", ".join(f"{sheet}!{lower_letter}{c.row} ({c.id}: {c.lower:g} .. {c.upper:g} "
                         f"around {c.nominal:g})" for c in limits[:5])
        ctx.warnings.append(f"{len(limits)} row{'s' if len(limits) > 1 else ''} look like absolute "
                            f"sizes in the deviation columns: {rows}; they are read as deviations "
                            "(added to the nominal). If Lower/Upper are limits, set "
                            "band_convention to limits; else check these rows")
    return contributors


def _cross_checks(contributors, table: Table, model: str, output_unit: str, ctx: ReadContext):
    sheet = table.sheet.title
    if model == "rv-reducer":
        for c in contributors:
            if c.model_id is None or c.sensitivity is not None:
                continue
            low, high = rv.KNOWN_BY_ID[c.model_id].typical
            typical = max(abs(low), abs(high))
            size = max(abs(c.lower), abs(c.upper))
            if typical > 0 and size > TYPICAL_FACTOR * typical:
                factor = size / typical
                hint = (" (about 1000x: typed in um with the Unit blank?)"
                        if 300 < factor < 3000 else "")
                ctx.warnings.append(f"{sheet}!{table.columns['id'].letter}{c.row}: the band of "
                                    f"'{c.id}' ({c.lower:g} .. {c.upper:g} mm) is {factor:,.0f} "
                                    f"times its typical size ({low:g} .. {high:g} mm){hint}")
        present = {c.model_id for c in contributors}
        missing = [k.id for k in rv.RV_CONTRIBUTORS if k.id not in present
                   and k.id not in ("parallelism_x", "parallelism_y")]
        if missing and present & {k.id for k in rv.RV_CONTRIBUTORS}:
            ctx.warnings.append(f"{sheet}: {len(missing)} of the model's contributors are not in "
                                f"the table and count as zero: {', '.join(missing)}; add their "
                                "rows, or combine this sheet with the full design (batch --base)")
    elif output_unit in LENGTH_UNITS and output_unit != "mm":
        factor = LENGTH_UNITS[output_unit]
        raw = [abs(c.sensitivity * factor) for c in contributors if c.sensitivity]
        suspicious = (1000.0, 0.001, 25.4, 1 / 25.4, 0.0254, 1 / 0.0254, 39.37007874015748)
        if raw and all(any(math.isclose(s, v, rel_tol=1e-3) for v in suspicious) for s in raw):
            ctx.warnings.append(f"{sheet}: every sensitivity is about ±{raw[0]:g} with the output "
                                f"in {output_unit}; for an output that is a length a sensitivity is "
                                "length per length (1 adds, -1 subtracts), so these make every "
                                f"dimension a {raw[0]:g}:1 lever. If the chain is 1:1, write ±1")


@dataclass
class Rows:
    """A contributors table read without its workbook's settings (a supplier's partial sheet:
    the base design gives the model and the units). ``problems`` empty when it read."""

    contributors: list[Contributor]
    table: Table | None
    problems: list[str]
    warnings: list[str]
    notes: list[str]


def read_rows(book: Book, options: ReadOptions, *, sheet_unit: str, output_unit: str) -> Rows:
    """The contributors table of ``book`` read as rows only: found, mapped and typed by the
    same rules as :func:`read_workbook`, every row's band and fields, no model checks (the
    rows need no sensitivity: the design they join gives it)."""
    ctx = ReadContext(book)
    table = locate_table(book, ctx, options)
    contributors = []
    if table is not None:
        apply_hidden(table, ctx)
        table_notes(table, ctx)
        # 'formula': the model whose rows need no sensitivity and carry no model checks
        contributors = read_contributors(table, "formula", sheet_unit, output_unit, "auto", ctx,
                                          rows_only=True)
    return Rows(contributors, table, ctx.problems, ctx.warnings, ctx.notes)
