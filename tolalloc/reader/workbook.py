"""The whole read of a workbook (:func:`read_workbook`): its table and settings, the
formula model's output compiled, the Profile target and Correlation sheets, and the
:class:`~tolalloc.project.Project` they make."""
from __future__ import annotations

import dataclasses
from pathlib import Path

from .. import rv
from ..correlation import CorrelationPair
from ..errors import InputError, WorkbookError
from ..iotools import Book, Sheet, file_sha256, load_book
from ..iotools.cells import split_reference
from ..iotools.xlsx import Unreadable
from ..layout import Table
from ..project import Project, Settings, TableInfo
from ..schema import (CORRELATION_HEADERS, CORRELATION_SHEET, GROUP_HEADER,
                      OUTPUT_FORMULA_HEADER, OUTPUT_STAGE_HEADER, OUTPUTS_SHEET,
                      PROFILE_TARGET_HEADERS, PROFILE_TARGET_SHEET, RHO_KEYS, SETTINGS_SHEET,
                      normalise)
from ..units import LENGTH_UNITS, length_unit
from .cells import ReadContext, bad_value, clean_id, formula_problem, read_number, short_list
from .outputs import output_sensitivities, output_stages, read_outputs, unused_column
from .settings import ReadOptions, read_settings
from .table import apply_hidden, locate_table, read_contributors, table_notes


def read_workbook(path: str | Path, options: ReadOptions | None = None) -> Project:
    """Read a workbook (or a supplier's sheet, an .xls, .ods or .csv) into a :class:`Project`;
    raise WorkbookError listing every problem."""
    path = Path(path)
    options = options or ReadOptions()
    with load_book(path, options.limits) as book:
        ctx = ReadContext(book)
        outputs_title = book.find(OUTPUTS_SHEET, normalise)
        specs = read_outputs(book.sheet(outputs_title), ctx, None, None) if outputs_title else []
        table = locate_table(book, ctx, options, tuple(spec.name for spec in specs))
        known_rv = table is not None and "id" in table.columns and any(
            rv.resolve_known_id(table.sheet.cell(r, table.columns["id"].index).text)
            for r in table.rows)
        settings, model, sheet_unit, convention = read_settings(book, ctx, table, options,
                                                                 known_rv, bool(specs))
        if table is not None:
            apply_hidden(table, ctx)
            table_notes(table, ctx)
        contributors = []
        if table is not None:
            output_unit = settings.output_unit if settings is not None else "mm"
            contributors = read_contributors(table, model, sheet_unit, output_unit, convention, ctx,
                                             outputs=bool(specs))
        outputs = ()
        if specs and settings is not None and table is not None:
            specs = [dataclasses.replace(
                spec, yield_target=settings.yield_target if spec.yield_target is None
                else spec.yield_target, unit=settings.output_unit if spec.unit is None
                else spec.unit) for spec in specs]
            sheet = book.sheet(outputs_title)
            if settings.model != "formula":
                unused_column(sheet, specs, "formula", OUTPUT_FORMULA_HEADER, "formula",
                              settings.model, ctx)
            if settings.model != "rv-reducer":
                unused_column(sheet, specs, "stage", OUTPUT_STAGE_HEADER, "rv-reducer",
                              settings.model, ctx)
            if settings.model == "rv-reducer":
                for name, column in table.outputs.items():
                    ctx.warnings.append(
                        f"{column.header.ref}: the column {column.label} is ignored: the "
                        f"sensitivities of the rv-reducer output '{name}' are its stage's, "
                        "from the model and the Sensitivity column; delete the column")
                outputs = output_stages(sheet, specs, contributors, ctx)
            elif settings.model != "formula":
                outputs = output_sensitivities(table, specs, contributors, ctx)
            elif contributors and not ctx.problems:
                for name, column in table.outputs.items():
                    ctx.warnings.append(
                        f"{column.header.ref}: the column {column.label} is ignored: the "
                        f"sensitivities of the formula output '{name}' are its formula's "
                        "gradient at the nominal; delete the column")
                outputs = _compile_outputs(book, sheet, specs, table, contributors, sheet_unit,
                                           ctx)
        if settings is not None and settings.joint_yield_target is not None and not specs:
            ctx.warnings.append(f"{settings.cells.get('joint_yield_target', 'Settings')}: "
                                "joint_yield_target is ignored: it is the yield several outputs "
                                "(an Outputs sheet) reach together, and this workbook has one "
                                "output (its target is yield_target)")
        formula = None
        if settings is not None and settings.model == "formula" and contributors \
                and not specs and not ctx.problems:
            formula = _compile_formula(book, settings, table, contributors, sheet_unit, ctx)
        target_title = book.find(PROFILE_TARGET_SHEET, normalise)
        target = _read_profile_target(book.sheet(target_title), ctx) if target_title else None
        correlation_title = book.find(CORRELATION_SHEET, normalise)
        pairs = (_read_correlation(book.sheet(correlation_title), ctx)
                 if correlation_title else ())
        if settings is not None:
            _correlation_notes(contributors, pairs, settings, table, correlation_title, ctx)
        parsed = tuple(book._cache)
        cached = {(title, cell.coordinate): cell.value for title in parsed
                  for cell in book.sheet(title).cells()
                  if cell.formula is not None and cell.value is not None
                  and not isinstance(cell.value, Unreadable)}
    if target_title and settings and not (settings.is_rv and settings.optimise_profile):
        ctx.warnings.append(f"{target_title}: the sheet is ignored: the profile optimiser runs only "
                            "for an rv-reducer model with optimise_profile = yes")
    if ctx.problems or settings is None:
        raise WorkbookError(ctx.problems or [f"{path}: the settings cannot be read"])
    info = None
    if table is not None:
        info = TableInfo(table.sheet.title, table.header_rows[1],
                         {name: column.index for name, column in table.columns.items()})
    return Project(settings, tuple(contributors), path, target or None, tuple(ctx.warnings),
                   tuple(ctx.notes), info, file_sha256(path), formula,
                   cached if book.format == "xlsx" else {}, parsed if book.format == "xlsx" else (),
                   pairs, outputs)


def _read_profile_target(sheet: Sheet, ctx: ReadContext) -> tuple[tuple[float, float], ...]:
    header_row = phi_col = target_col = None
    for r in sheet.row_numbers()[:20]:
        found = {normalise(c.text): c.column for c in sheet.rows[r].values() if not c.blank}
        if "phi" in found and "target" in found:
            header_row, phi_col, target_col = r, found["phi"], found["target"]
            break
    if header_row is None:
        ctx.add(sheet.title, "the sheet is empty or has no header row; expected a header row with "
                + ", ".join(PROFILE_TARGET_HEADERS))
        return ()
    points = []
    for r in sheet.row_numbers():
        if r <= header_row:
            continue
        phi_cell, target_cell = sheet.cell(r, phi_col), sheet.cell(r, target_col)
        if phi_cell.empty and target_cell.empty:
            continue
        phi = read_number(phi_cell, ctx, "the roll angle phi in deg (0 to 180)")
        target = read_number(target_cell, ctx, "the target clearance in mm")
        if phi is not None and not 0.0 <= phi[0] <= 180.0:
            ctx.add(phi_cell.ref, f"phi {phi[0]:g} deg lies outside 0 to 180")
        if phi is not None and target is not None:
            points.append((phi[0], target[0]))
    if len(points) < 3 and not ctx.problems:
        ctx.add(sheet.title, f"the profile target has {len(points)} point"
                f"{'' if len(points) == 1 else 's'}; give at least 3 rows of Phi [deg] and Target "
                "[mm], or delete the sheet to use profile_target")
    return tuple(points)


def _read_correlation(sheet: Sheet, ctx: ReadContext) -> tuple[CorrelationPair, ...]:
    """The Correlation sheet's pairs: a header row with two ID columns and a Rho column
    (CORRELATION_HEADERS), then one pair a row; the IDs and rho checked later
    (tolalloc.correlation), here only that each cell holds an ID or a number."""
    header_row = columns = None
    for r in sheet.row_numbers()[:20]:
        ids = [c.column for c in sheet.rows[r].values()
               if not c.blank and normalise(c.text).rstrip("_12") == "id"]
        rho = [c.column for c in sheet.rows[r].values()
               if not c.blank and normalise(c.text) in RHO_KEYS]
        if len(ids) >= 2 and rho:
            header_row, columns = r, (ids[0], ids[1], rho[0])
            break
    if header_row is None:
        ctx.add(sheet.title, "no header row found; expected a row with "
                + ", ".join(CORRELATION_HEADERS) + " (the two IDs of a pair and their "
                "correlation rho), or delete the sheet")
        return ()
    pairs = []
    for r in sheet.row_numbers():
        if r <= header_row:
            continue
        first, second, rho_cell = (sheet.cell(r, c) for c in columns)
        if first.empty and second.empty and rho_cell.empty:
            continue
        ok = True
        for cell in (first, second):
            if formula_problem(cell, ctx) or bad_value(cell, ctx, "an ID"):
                ok = False
            elif cell.blank:
                ctx.add(cell.ref, "the pair needs two IDs; write the ID of a contributor or "
                        "clear the row")
                ok = False
        rho = read_number(rho_cell, ctx, "the correlation rho between -1 and 1")
        if ok and rho is not None:
            pairs.append(CorrelationPair(clean_id(first.text), clean_id(second.text),
                                         rho[0], rho_cell.ref, (first.ref, second.ref)))
    return tuple(pairs)


def _correlation_notes(contributors, pairs, settings: Settings, table: Table | None,
                       title: str | None, ctx: ReadContext) -> None:
    """What the correlations read mean, said: the groups without a rho (a problem), a rho
    without groups (ignored), the correlated rows, and the reading of rho for non-normal rows."""
    grouped = [c for c in contributors if c.group]
    rho_cell = settings.cells.get("group_correlation", SETTINGS_SHEET)
    if grouped and settings.group_correlation is None:
        column = table.columns["group"].index
        ids = short_list([c.id for c in grouped])
        ctx.add(table.sheet.cell(grouped[0].row, column).ref, f"the rows {ids} "
                f"have a {GROUP_HEADER} but the Settings give no group_correlation; add the "
                "key group_correlation with the rho of rows of one group (e.g. 0.5)")
    elif settings.group_correlation is not None and not grouped:
        ctx.warnings.append(f"{rho_cell}: group_correlation is ignored: no row has a "
                            f"{GROUP_HEADER}")
    named = {p.first.casefold() for p in pairs} | {p.second.casefold() for p in pairs}
    if settings.group_correlation is not None and grouped:
        labels = {}
        for c in grouped:
            labels.setdefault(c.group.casefold(), []).append(c)
        named |= {c.id.casefold() for rows in labels.values() if len(rows) > 1 for c in rows}
        ctx.note(rho_cell, f"{len(grouped)} rows in {len(labels)} Correlation group"
                 f"{'' if len(labels) == 1 else 's'}, rho {settings.group_correlation:g} within "
                 "a group")
    if title and pairs:
        ctx.note(title, f"{len(pairs)} correlated pair{'' if len(pairs) == 1 else 's'} read")
    other = [c.id for c in contributors if c.id.casefold() in named
             and (c.distribution != "normal" or getattr(c, "law", None) is not None)]
    if other:
        ctx.warnings.append(
            f"{title or CORRELATION_SHEET}: rho is the correlation of the rows' normal scores "
            f"(a Gaussian copula); for the non-normal rows {short_list(other)} their linear "
            "correlation is a little smaller (two uniform rows: (6/pi) asin(rho/2), 0.59 for "
            "rho 0.6), so the RSS sigma, which uses rho, is slightly off: larger where their "
            "terms add, smaller where they cancel; the Monte Carlo draws the copula itself")


def _read_cells_resolver():
    """A WorkbookResolver that records the cells the compiled formula reads."""
    from ..formula import WorkbookResolver

    class ReadCells(WorkbookResolver):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.read: set[tuple[str, str]] = set()

        def cell(self, sheet: str, coordinate: str):
            self.read.add((sheet, coordinate))
            return super().cell(sheet, coordinate)

    return ReadCells


def _compile_formula(book: Book, settings: Settings, table: Table, contributors, sheet_unit: str,
                     ctx: ReadContext):
    """The formula model's output compiled to numpy (tolalloc.formula): ``output_formula``
    over the IDs, or the formula of ``output_cell`` with its references followed to the
    Contributors' Nominal cells (each holds the row's value: nominal plus deviation)."""
    from ..formula import compile_cell, compile_expression, parse_cell_reference

    try:
        if settings.output_formula:
            return compile_expression(settings.output_formula, [c.id for c in contributors],
                                      where=settings.cells.get("output_formula", "output_formula"))
        where = settings.cells.get("output_cell", "output_cell")
        try:
            sheet, coordinate = parse_cell_reference(settings.output_cell)
        except ValueError as error:
            ctx.add(where, f"{error}; write the cell as Sheet!B7")
            return None
        resolver = _nominal_resolver(book, table, contributors, sheet_unit, ctx, "output_cell")
        if resolver is None:
            return None
        compiled = compile_cell(resolver, sheet, coordinate, len(contributors))
        _formula_reads_left_out(table, resolver.read, ctx)
        return None if ctx.problems else compiled
    except InputError as error:
        ctx.problems.extend(error.problems)
        return None


def _nominal_resolver(book: Book, table: Table, contributors, sheet_unit: str, ctx: ReadContext,
                      what: str):
    """The workbook's cells for compile_cell, each contributor's Nominal cell its value (None
    with a problem without a Nominal column); it records the cells a formula reads."""
    from ..formula import ContributorCell

    nominal = table.columns.get("nominal")
    if nominal is None:
        ctx.add(table.sheet.title, f"{what} needs a Nominal column: the model's formula "
                "refers to each contributor through its Nominal cell")
        return None
    scale = 1.0 / LENGTH_UNITS[ctx.legend.get("nominal", sheet_unit)]
    if nominal.bracket and length_unit(nominal.bracket):
        scale = 1.0 / LENGTH_UNITS[length_unit(nominal.bracket)]
    values = {(table.sheet.title, f"{nominal.letter}{c.row}"): ContributorCell(j, scale)
              for j, c in enumerate(contributors)}
    cells = {}
    for title in book.titles:
        for cell in book.sheet(title).cells():
            content = cell.formula if cell.formula is not None else cell.value
            if isinstance(content, str) and cell.formula is None and content.startswith("="):
                content = "'" + content  # text is data, never a formula
            cells[(title, cell.coordinate)] = content
    return _read_cells_resolver()(cells, book.defined_names, values, sheets=book.titles)


def _compile_outputs(book: Book, sheet: Sheet, specs, table: Table, contributors,
                     sheet_unit: str, ctx: ReadContext) -> tuple:
    """Each output of a formula model compiled from its Formula cell, as the single output's
    formula is: a formula typed in the cell is that cell's (its references followed to the
    Contributors' Nominal cells, like output_cell), a text that is a cell reference (Model!B7)
    the formula of that cell, any other text a formula over the IDs (like output_formula)."""
    from ..formula import compile_cell, compile_expression, parse_cell_reference

    resolver = None
    filled = []
    for spec in specs:
        ref = spec.cells.get("formula")
        if ref is None:
            ctx.add(spec.cells.get("name", sheet.title), f"the output '{spec.name}' of a "
                    f"formula model needs its formula: add a {OUTPUT_FORMULA_HEADER} column to "
                    f"{sheet.title} with each output's formula over the contributor IDs "
                    "(=Bore-Pin) or the cell that holds it (Model!B7)")
            continue
        row, column = split_reference(ref.split("!")[-1])
        cell = sheet.cell(row, column)
        if cell.blank and cell.formula is None:
            ctx.add(ref, f"the output '{spec.name}' has no formula; write its formula over the "
                    "contributor IDs (=Bore-Pin) or the cell that holds it (Model!B7)")
            continue
        try:
            target = None
            if cell.formula is not None:
                target = (sheet.title, cell.coordinate)
            else:
                try:
                    target = parse_cell_reference(cell.text)
                except ValueError:
                    compiled = compile_expression(cell.text, [c.id for c in contributors],
                                                  where=ref)
            if target is not None:
                resolver = resolver or _nominal_resolver(book, table, contributors, sheet_unit,
                                                         ctx, f"{ref} (a formula over cells)")
                if resolver is None:
                    return ()
                compiled = compile_cell(resolver, *target, len(contributors))
        except InputError as error:
            ctx.problems.extend(error.problems)
            continue
        filled.append(dataclasses.replace(spec, formula=compiled))
    if resolver is not None:
        _formula_reads_left_out(table, resolver.read, ctx)
    return tuple(filled)


def _formula_reads_left_out(table: Table, read: set, ctx: ReadContext) -> None:
    """A problem for every typed cell of a table row read as no contributor (a summary row,
    a hidden row left out) that the output formula reads: it would count at its typed
    value, without its band."""
    left = list(ctx.left_out)
    for ref, why in table.skipped:
        left.append((split_reference(ref.split("!")[-1])[0],
                     why.split(";")[0].removesuffix(", not a contributor")))
    fixes = {"a hidden row": "set hidden_rows to include, or take the row out of the formula"}
    for row, why in left:
        for column in sorted(table.columns.values(), key=lambda c: c.index):
            cell = table.sheet.cell(row, column.index)
            if (table.sheet.title, cell.coordinate) in read and cell.formula is None \
                    and not cell.blank:
                fix = fixes.get(why, "take the row out of the formula, or rename its ID so that "
                                "it is read as a contributor")
                ctx.add(cell.ref, f"the output formula reads this cell, but its row is not a "
                        f"contributor ({why}): the formula would count it at its typed value "
                        f"without its band; {fix}")
                break
