"""Several outputs (tolalloc.outputs): the Outputs sheet, one output a row, and each output's
``Sensitivity[NAME]`` column of the contributors table (found by tolalloc.layout.find_table
with the sheet's names), a formula model's Formula or an rv-reducer model's Stage column."""
from __future__ import annotations

import dataclasses
import math

from ..iotools import Sheet
from ..iotools.cells import split_reference
from ..layout import Table
from ..project import RV_STAGE_KEYS, OutputSpec
from ..schema import (OUTPUT_FORMULA_HEADER, OUTPUT_SENSITIVITY_HEADER, OUTPUT_STAGE_ALIASES,
                      OUTPUT_STAGE_HEADER, OUTPUT_STAGE_TOTAL, OUTPUTS_HEADERS, OUTPUTS_SHEET,
                      RV_STAGES, normalise, rv_stage)
from ..units import LENGTH_UNITS
from .cells import ReadContext, bad_value, clean_id, describe, formula_problem, read_number
from .cells import short_list
from .settings import _fraction, _output_unit, limit_problem


def read_outputs(sheet: Sheet, ctx: ReadContext, yield_target: float | None,
                 output_unit: str | None) -> list[OutputSpec]:
    """The Outputs sheet: a header row with Name, Lower limit and Upper limit (Yield target
    and Unit optional: the Settings' where blank; OUTPUTS_HEADERS), then one output a row;
    the sensitivities are filled in from the contributors table (:func:`output_sensitivities`).
    A blank limit is an open side, said in the notes; a blank yield target or unit is
    ``yield_target`` / ``output_unit`` (None: filled in from the Settings by the caller).
    A formula model's Formula column (OUTPUT_FORMULA_HEADER) is kept as its cell,
    ``cells['formula']``, compiled by the workbook reader; an rv-reducer model's Stage column
    (OUTPUT_STAGE_HEADER) as ``cells['stage']``, read by :func:`output_stages`."""
    wanted = {normalise(h): normalise(h)
              for h in OUTPUTS_HEADERS + (OUTPUT_FORMULA_HEADER, OUTPUT_STAGE_HEADER)}
    wanted.update((alias, normalise(OUTPUT_STAGE_HEADER)) for alias in OUTPUT_STAGE_ALIASES)
    header_row = columns = None
    for r in sheet.row_numbers()[:20]:
        found = {wanted[normalise(c.text)]: c.column for c in sheet.rows[r].values()
                 if not c.blank and normalise(c.text) in wanted}
        if {"name", "lower_limit", "upper_limit"} <= found.keys():
            header_row, columns = r, found
            break
    if header_row is None:
        ctx.add(sheet.title, "no header row found; expected a row with "
                + ", ".join(OUTPUTS_HEADERS) + " (Yield target and Unit may be left out; a "
                f"formula model adds {OUTPUT_FORMULA_HEADER}, an rv-reducer model "
                f"{OUTPUT_STAGE_HEADER}), or delete the sheet")
        return []
    specs, first = [], {}
    for r in sheet.row_numbers():
        if r <= header_row:
            continue
        cells = {key: sheet.cell(r, column) for key, column in columns.items()}
        if all(c.empty for c in cells.values()):
            continue
        name_cell = cells["name"]
        if formula_problem(name_cell, ctx) or bad_value(name_cell, ctx, "an output name"):
            continue
        if name_cell.blank:
            ctx.add(name_cell.ref, "the output needs a Name; write one or clear the row")
            continue
        name = clean_id(name_cell.text)
        if name.casefold() in first:
            ctx.add(name_cell.ref, f"the output '{name}' is given twice (first at "
                    f"{first[name.casefold()]}); keep one row")
            continue
        first[name.casefold()] = name_cell.ref
        limits = []
        for key, open_side, side in (("lower_limit", -math.inf, "lower"),
                                     ("upper_limit", math.inf, "upper")):
            cell = cells[key]
            if cell.blank:
                ctx.note(cell.ref, f"blank: the output '{name}' has no {side} limit")
                limits.append(open_side)
                continue
            found = read_number(cell, ctx, f"the {side} limit of the output '{name}'")
            problem = None if found is None else limit_problem(
                f"the {side} limit of '{name}'", found[0])
            if problem:
                ctx.add(cell.ref, problem)
            limits.append(None if found is None or problem else found[0])
        fraction, bad = yield_target, False
        cell = cells.get("yield_target")
        if cell is not None and not cell.blank:
            fraction = _fraction(cell, ctx)
            if fraction is None or not 0.0 < fraction < 1.0:
                ctx.add(cell.ref, f"{describe(cell.value)} is not a fraction between 0 and 1; "
                        "write it as 0.9973 or 99.73%")
                bad = True
        cell = cells.get("unit")
        unit = output_unit if cell is None or cell.blank else _output_unit(cell.text)
        if None in limits or bad:
            continue
        if limits[0] > limits[1]:
            ctx.add(cells["lower_limit"].ref, f"the lower limit {limits[0]:g} of '{name}' is above "
                    f"its upper limit {limits[1]:g}; the window is [Lower limit, Upper limit]")
            continue
        specs.append(OutputSpec(name, limits[0], limits[1], fraction, unit, (),
                                {key: c.ref for key, c in cells.items()}))
    if not specs and not ctx.problems:
        ctx.add(sheet.title, "the sheet lists no output; give one output a row or delete it")
    return specs


def output_sensitivities(table: Table, specs: list[OutputSpec], contributors,
                         ctx: ReadContext) -> tuple[OutputSpec, ...]:
    """Each output's sensitivities from its Sensitivity[NAME] column, one per contributor: a
    ratio (output unit per row unit, like a Sensitivity without a unit) converted to output
    unit per mm; a blank cell is 0, the row not in that output, said in the notes; an output
    without a column is a problem."""
    filled = []
    for spec in specs:
        column = table.outputs.get(spec.name)
        if column is None:
            ctx.add(spec.cells.get("name", OUTPUTS_SHEET), f"the output '{spec.name}' has no "
                    f"{OUTPUT_SENSITIVITY_HEADER.format(name=spec.name)} column on "
                    f"{table.sheet.title}; add it with each row's sensitivity to this output")
            continue
        out_mm = LENGTH_UNITS.get(spec.unit)
        factor = 1.0 / out_mm if out_mm else 1.0
        values, blank = [], []
        for c in contributors:
            cell = table.sheet.cell(c.row, column.index)
            if cell.blank:
                values.append(0.0)
                blank.append(c.id)
                continue
            found = read_number(cell, ctx, f"the sensitivity of '{c.id}' to the output '{spec.name}'")
            values.append(0.0 if found is None else found[0] * factor)
        if blank:
            ctx.note(column.header.ref, f"{len(blank)} row{'s' if len(blank) > 1 else ''} "
                     f"without a value ({short_list(blank)}) "
                     f"{'do' if len(blank) > 1 else 'does'} not enter '{spec.name}'")
        filled.append(dataclasses.replace(spec, sensitivities=tuple(values)))
    return tuple(filled)


#: an rv-reducer output's Stage, in a message
STAGE_CHOICES = (f"{', '.join(RV_STAGES[:-1])} or {RV_STAGES[-1]} (a stage of the reducer alone) "
                 f"or {OUTPUT_STAGE_TOTAL} (its whole lost motion)")


def output_stages(sheet: Sheet, specs: list[OutputSpec], contributors,
                  ctx: ReadContext) -> tuple[OutputSpec, ...]:
    """The rv-reducer model's outputs: each its Stage (``OutputSpec.stage``, 'stage1' ...
    or 'total'; written 2, 2.0, 'stage 2' as the Contributors' Stage, schema.rv_stage); a
    blank or unknown Stage is a problem at its cell, so are a stage no contributor is in
    and a Unit other than arcmin (the model's output unit)."""
    filled = []
    for spec in specs:
        ref = spec.cells.get("stage")
        if ref is None:
            ctx.add(spec.cells.get("name", sheet.title), f"the output '{spec.name}' of an "
                    f"rv-reducer model needs a Stage: add a {OUTPUT_STAGE_HEADER} column to "
                    f"{sheet.title} with each output's stage, {STAGE_CHOICES}")
            continue
        cell = sheet.cell(*split_reference(ref.split("!")[-1]))
        if formula_problem(cell, ctx) or bad_value(cell, ctx, f"a stage, {STAGE_CHOICES}"):
            continue
        text = rv_stage(cell.text)
        if text not in RV_STAGES + (OUTPUT_STAGE_TOTAL,):
            ctx.add(cell.ref, f"the output '{spec.name}' needs a Stage, {STAGE_CHOICES} (got "
                    f"{describe(cell.value) if not cell.blank else 'nothing'})")
            continue
        if text != OUTPUT_STAGE_TOTAL and not any(c.stage == text for c in contributors):
            ctx.add(cell.ref, f"the output '{spec.name}' is stage {text}, and no contributor is "
                    f"in stage {text}: add its rows, or delete the output")
            continue
        unit_ref = spec.cells.get("unit")
        if spec.unit.casefold() != "arcmin":
            ctx.add(unit_ref or spec.cells.get("name", sheet.title),
                    f"the output '{spec.name}' is in {spec.unit}, and the rv-reducer model's "
                    "outputs are in arcmin (lost motion of the output shaft): write arcmin or "
                    "clear the cell")
            continue
        ctx.note(cell.ref, f"the output '{spec.name}' is "
                 + ("the reducer's total lost motion" if text == OUTPUT_STAGE_TOTAL
                    else f"stage {text} of the reducer alone"))
        filled.append(dataclasses.replace(
            spec, unit="arcmin",
            stage="total" if text == OUTPUT_STAGE_TOTAL else RV_STAGE_KEYS[RV_STAGES.index(text)]))
    return tuple(filled)


def unused_column(sheet: Sheet, specs: list[OutputSpec], key: str, header: str, wanted: str,
                  model: str, ctx: ReadContext) -> None:
    """A problem for each filled cell of the Outputs column ``key`` (its ``header``) that only
    the ``wanted`` model reads, in a workbook of ``model``."""
    for spec in specs:
        ref = spec.cells.get(key)
        cell = None if ref is None else sheet.cell(*split_reference(ref.split("!")[-1]))
        if cell is not None and not (cell.blank and cell.formula is None):
            ctx.add(ref, f"the {header} column is read for the {wanted} model, and this "
                    f"workbook's model is {model}: clear the cell, or set model to {wanted}")
