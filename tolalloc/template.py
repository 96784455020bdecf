"""Blank templates (and filled samples) generated from the schema.

``templates/rv-reducer.xlsx`` and ``templates/linear-stack.xlsx`` are this module's output
for empty inputs; a test keeps the shipped files in sync with it.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from openpyxl import Workbook
from openpyxl.comments import Comment
from openpyxl.styles import Alignment, Border, Font, PatternFill, Side
from openpyxl.utils import get_column_letter
from openpyxl.worksheet.datavalidation import DataValidation

from . import __version__, formula_example, rv
from .errors import OutputError
from .formula import ContributorCell, WorkbookResolver, compile_cell
from .xlsxio import save_workbook
from .schema import (COLUMNS, CONTRIBUTORS_SHEET, CORRELATION_HEADERS, CORRELATION_SHEET,
                     GROUP_HEADER, INSTRUCTIONS_SHEET, KEY_HEADER, NOTE_HEADER,
                     OUTPUT_FORMULA_HEADER, OUTPUT_SENSITIVITY_HEADER, OUTPUT_STAGE_HEADER,
                     OUTPUT_STAGE_TOTAL, OUTPUTS_HEADERS, OUTPUTS_SHEET, RV_STAGES, SETTINGS,
                     SETTINGS_SHEET, UNIT_HEADER, VALUE_HEADER)

HEADER_FONT = Font(bold=True, color="FFFFFF")
HEADER_FILL = PatternFill("solid", start_color="305496")
GROUP_FILL = PatternFill("solid", start_color="8EA9DB")
INPUT_FILL = PatternFill("solid", start_color="FFF2CC")
THIN = Side(style="thin", color="BFBFBF")
INPUT_BORDER = Border(left=THIN, right=THIN, top=THIN, bottom=THIN)
TITLE_FONT = Font(bold=True, size=14, color="305496")
#: rows prepared with dropdowns and input styling in the Contributors sheet
INPUT_ROWS = 200

MODEL_TITLES = {"rv-reducer": "RV reducer backlash", "linear": "Linear tolerance stack",
                "formula": "Stack given by an Excel formula"}
#: the sheet of the formula template that computes the output from the Nominal cells
MODEL_SHEET = "Model"


def _header_row(ws, headers: Sequence[str], notes: Sequence[str] = ()) -> None:
    for column, header in enumerate(headers, start=1):
        cell = ws.cell(row=1, column=column, value=header)
        cell.font = HEADER_FONT
        cell.fill = HEADER_FILL
        cell.alignment = Alignment(horizontal="center", vertical="center", wrap_text=True)
        if column <= len(notes) and notes[column - 1]:
            cell.comment = Comment(notes[column - 1], "tolalloc")
    ws.freeze_panes = "A2"


def _print_setup(ws, last_column: int, last_row: int, *, header_rows: int = 0) -> None:
    """Print ``ws`` landscape, one page wide (as many pages long as it takes), the area
    A1 to (last_row, last_column) and the first ``header_rows`` rows repeated on each page."""
    ws.page_setup.orientation = "landscape"
    ws.page_setup.fitToWidth = 1
    ws.page_setup.fitToHeight = 0
    ws.sheet_properties.pageSetUpPr.fitToPage = True
    ws.print_area = f"A1:{get_column_letter(last_column)}{last_row}"
    if header_rows:
        ws.print_title_rows = f"1:{header_rows}"


def _list_validation(ws, choices: Sequence[str], cells: str, title: str) -> None:
    validation = DataValidation(type="list", formula1='"' + ",".join(choices) + '"',
                                allow_blank=True, showErrorMessage=True, errorTitle=title,
                                error="Choose one of: " + ", ".join(choices))
    validation.add(cells)
    ws.add_data_validation(validation)


def _settings_sheet(wb: Workbook, model: str, values: Mapping[str, object]) -> None:
    ws = wb.create_sheet(SETTINGS_SHEET)
    _header_row(ws, (KEY_HEADER, VALUE_HEADER, UNIT_HEADER, NOTE_HEADER))
    row = 2
    for spec in SETTINGS:
        if model not in spec.models:
            continue
        ws.cell(row=row, column=1, value=spec.key)
        required = model in spec.required
        # a required key has no default to offer (a linear stack's window, the geometry)
        value = values.get(spec.key, model if spec.key == "model" else
                           (None if required else spec.default))
        cell = ws.cell(row=row, column=2, value=value)
        cell.fill = INPUT_FILL
        cell.border = INPUT_BORDER
        note = spec.description + (" (required)" if required else "")
        if spec.unit == "output unit" and model != "rv-reducer":
            unit = None  # follows output_unit: a fixed Unit cell would go stale when it changes
            note += "; in the output_unit"
        else:
            unit = spec.unit_for(model) or None
        ws.cell(row=row, column=3, value=unit)
        ws.cell(row=row, column=4, value=note)
        if spec.choices:
            _list_validation(ws, spec.choices, f"B{row}", spec.key)
        row += 1
    for letter, width in zip("ABCD", (28, 14, 9, 70)):
        ws.column_dimensions[letter].width = width
    _print_setup(ws, 4, row - 1, header_rows=1)


def _contributors_sheet(wb: Workbook, model: str, rows: Sequence[Mapping[str, object]]) -> None:
    ws = wb.create_sheet(CONTRIBUTORS_SHEET)
    headers = [c.header for c in COLUMNS]
    _header_row(ws, headers, [f"{c.description}" for c in COLUMNS])
    for column, spec in enumerate(COLUMNS, start=1):
        letter = get_column_letter(column)
        ws.column_dimensions[letter].width = spec.width
        if spec.group == "Allocation":
            ws.cell(row=1, column=column).fill = GROUP_FILL
        for r in range(2, INPUT_ROWS + 2):
            cell = ws.cell(row=r, column=column)
            cell.fill = INPUT_FILL
            cell.border = INPUT_BORDER
        span = f"{letter}2:{letter}{INPUT_ROWS + 1}"
        choices = spec.choices
        if spec.header == "Stage" and model == "rv-reducer":
            choices = RV_STAGES
        if choices:
            _list_validation(ws, choices, span, spec.header)
    if not rows and model == "rv-reducer":
        rows = [{"ID": c.id, "Description": c.description, "Stage": c.stage}
                for c in rv.RV_CONTRIBUTORS if c.id not in ("parallelism_x", "parallelism_y")]
    for r, values in enumerate(rows, start=2):
        for column, spec in enumerate(COLUMNS, start=1):
            if spec.header in values:
                ws.cell(row=r, column=column, value=values[spec.header])
    _print_setup(ws, len(COLUMNS), max(INPUT_ROWS, len(rows)) + 1, header_rows=1)


def _instructions_sheet(wb: Workbook, model: str) -> None:
    ws = wb.active
    ws.title = INSTRUCTIONS_SHEET
    ws.column_dimensions["A"].width = 32
    ws.column_dimensions["B"].width = 16
    ws.column_dimensions["C"].width = 90
    ws["A1"] = f"tolalloc template: {MODEL_TITLES[model]}"
    ws["A1"].font = TITLE_FONT
    sensitivity = {
        "rv-reducer": "Sensitivity: leave it blank for the known IDs below (the RV model computes "
                      "it, docs/model.md); a row of your own gives it in arcmin per mm.",
        "linear": "Sensitivity: for an output that is a length, output length per length of the "
                  "dimension (+1 adds, -1 subtracts); for any other output, output unit per mm.",
        "formula": "Sensitivity: not used; the output is the formula in output_cell (here "
                   f"{MODEL_SHEET}!B7), which reads each contributor through its Nominal cell "
                   "(Formulas > Name Manager); tolalloc evaluates it with every row's value = "
                   "Nominal + deviation, and reports its true worst case beside the linearised one.",
    }[model]
    lines = [
        "1. Fill the yellow cells of the Settings sheet (keys are case-insensitive; do not rename them).",
        "2. List one error source per row in Contributors: the ID and its band, Lower and Upper "
        "as deviations from the Nominal (a supplier's sheet may give Tol +/Tol -, Min/Max or a "
        "Tolerance such as ±0.02 instead).",
        "Fits and general tolerances: an ISO 286 tolerance class in the Nominal (Ø20 H7), the "
        "Tolerance (H7, 25 g6) or a Fit column is read into the band from ISO 286-1:2010; a row "
        "with no band takes the ISO 2768-1 class of general_tolerance (ISO 2768-m) or of its "
        "Tolerance / Fit cell at its Nominal. Each band read so is listed by tolalloc check.",
        "GD&T rows: a feature control frame in the Tolerance (⌖ Ø0.05 Ⓜ A B, 0.05 TIR, ⏥ 0.02), "
        "or a Type column (position, runout, profile, form, orientation, float, or flatness, "
        "TIR, ...) with the tolerance in the Tolerance, is read into its equivalent band "
        "(position ±t/2, at MMC / LMC + the bonus from a Feature size column such as Ø10 H7; "
        "runout ±TIR/2; profile ±t/2; form and orientation 0 / +t; float ±half the largest "
        "clearance; datum shift Ø10 H7 ±half the datum feature's size tolerance), said by "
        "tolalloc check (docs/model.md section 12).",
        "Units: a unit in a header (Lower [um]) applies to that column; a row's Unit to its "
        "deviations (Lower, Upper, tolerances, Min width, envelopes); the Nominal takes its "
        "header's unit or length_unit (default: the output unit when that is a length, else mm).",
        "3. Run:  tolalloc check FILE.xlsx   then   tolalloc run FILE.xlsx",
        "Distributions: uniform (default), normal (band = +-3 sigma, or sigma from Cp/Cpk; Shift "
        "says where a Cp/Cpk mean sits), triangular, truncated-normal, rayleigh (radial errors, "
        "Lower >= 0).",
        sensitivity,
        *([f"Correlation: rows made in one lot or on one setup share a {GROUP_HEADER} label, "
           "correlated with the Settings' group_correlation; single pairs go on a "
           f"'{CORRELATION_SHEET}' sheet with the headers {', '.join(CORRELATION_HEADERS)} (one "
           "pair a row, rho from -1 to 1, overriding the group's). The correlations must be "
           "positive semi-definite; the RSS uses a^T Sigma a and the Monte Carlo a Gaussian "
           "copula with each row's own distribution; the exact yield, the rare-event yield and "
           "the statistical allocation are refused with them."] if model != "formula" else []),
        f"Several outputs: an '{OUTPUTS_SHEET}' sheet with the headers "
        f"{', '.join(OUTPUTS_HEADERS)} lists them, one output a row (a blank limit is an open "
        "side, a blank target or unit the Settings'), and "
        + {"linear": f"Contributors give each output a "
                     f"{OUTPUT_SENSITIVITY_HEADER.format(name='NAME')} column (blank: the row "
                     "is not in that output)",
           "formula": f"a {OUTPUT_FORMULA_HEADER} column on it gives each output's formula "
                      f"(=bore-pin, or the cell that holds it, {MODEL_SHEET}!B7)",
           "rv-reducer": f"a {OUTPUT_STAGE_HEADER} column on it gives each output's stage "
                         f"(1, 2, 3 or {OUTPUT_STAGE_TOTAL}; in arcmin)"}[model]
        + ". tolalloc run then runs each output as a workbook of its own, allocates for every "
        "window at once where method asks, and gives the yield of all outputs inside their "
        "windows together.",
        "Formulas are fine in input cells, as long as the file was last saved by Excel or "
        "LibreOffice (which store their results).",
        f"Generated by tolalloc {__version__}.",
    ]
    for r, line in enumerate(lines, start=3):
        ws.cell(row=r, column=1, value=line)
    r = len(lines) + 4
    ws.cell(row=r, column=1, value="Settings keys").font = Font(bold=True)
    r += 1
    for spec in SETTINGS:
        if model not in spec.models:
            continue
        ws.cell(row=r, column=1, value=spec.key)
        ws.cell(row=r, column=2, value=spec.unit_for(model, "output_unit") or None)
        choice = f" Choices: {', '.join(spec.choices)}." if spec.choices else ""
        ws.cell(row=r, column=3, value=spec.description + "." + choice)
        r += 1
    r += 1
    ws.cell(row=r, column=1, value="Contributors columns").font = Font(bold=True)
    r += 1
    for spec in COLUMNS:
        ws.cell(row=r, column=1, value=spec.header)
        ws.cell(row=r, column=2, value="required" if spec.required else spec.group.lower())
        choice = f" Choices: {', '.join(spec.choices)}." if spec.choices else ""
        ws.cell(row=r, column=3, value=spec.description + "." + choice)
        r += 1
    if model == "rv-reducer":
        r += 1
        ws.cell(row=r, column=1, value="Known RV contributor IDs").font = Font(bold=True)
        ws.cell(row=r, column=2, value="stage").font = Font(bold=True)
        ws.cell(row=r, column=3, value="description; aliases accepted").font = Font(bold=True)
        r += 1
        for known in rv.RV_CONTRIBUTORS:
            ws.cell(row=r, column=1, value=known.id)
            ws.cell(row=r, column=2, value=known.stage)
            ws.cell(row=r, column=3, value=f"{known.description}; aliases: "
                    + ", ".join(known.aliases) + f"; typical band {known.typical[0]:g} .. "
                    f"{known.typical[1]:g} mm")
            r += 1
    _print_setup(ws, 3, ws.max_row)


def build_workbook(model: str, settings: Mapping[str, object] | None = None,
                   rows: Sequence[Mapping[str, object]] = ()) -> Workbook:
    """A template workbook for ``model``; ``settings`` and ``rows`` fill it (for samples).

    rows : mappings from Contributors header to value.
    """
    wb = Workbook()
    _instructions_sheet(wb, model)
    _settings_sheet(wb, model, dict(settings or {}))
    _contributors_sheet(wb, model, rows)
    return wb


def template_name(model: str) -> str:
    """File name of the shipped template for ``model``."""
    return {"rv-reducer": "rv-reducer.xlsx", "linear": "linear-stack.xlsx",
            "formula": "formula.xlsx"}[model]


def build_formula_example(settings: Mapping[str, object] | None = None,
                          rows: Sequence[Mapping[str, object]] | None = None):
    """The formula template: the worked example of :mod:`tolalloc.formula_example` (a pin in
    a bore located by coordinates) with its ``Model`` sheet, each contributor ID a defined
    name of its Nominal cell. Returns (workbook, cached values of the Model's formulas at the
    nominal, for :func:`tolalloc.xlsxio.save_workbook`)."""
    import numpy as np
    from openpyxl.workbook.defined_name import DefinedName

    values = dict(formula_example.SETTINGS)
    values.update(settings or {})
    if rows is None:
        rows = [{"ID": r.id, "Description": r.description, "Nominal": r.nominal,
                 "Lower": r.lower, "Upper": r.upper, "Unit": "mm",
                 "Distribution": r.distribution} for r in formula_example.ROWS]
    wb = build_workbook("formula", values, rows)
    model = wb.create_sheet(MODEL_SHEET)
    model["A1"] = "Pin in a bore located by coordinates (tolalloc.formula_example)"
    model["A1"].font = TITLE_FONT
    model.column_dimensions["A"].width = 36
    for cell, label, text in formula_example.MODEL_CELLS:
        model[f"A{cell[1:]}"] = label
        model[cell] = text
    _print_setup(model, 2, model.max_row)
    nominal = get_column_letter([c.header for c in COLUMNS].index("Nominal") + 1)
    contributors = {}
    for r, row in enumerate(rows, start=2):
        wb.defined_names[row["ID"]] = DefinedName(row["ID"],
                                                  attr_text=f"{CONTRIBUTORS_SHEET}!${nominal}${r}")
        contributors[(CONTRIBUTORS_SHEET, f"{nominal}{r}")] = ContributorCell(r - 2)
    resolver = WorkbookResolver.from_openpyxl(wb, contributors)
    x = np.array([row["Nominal"] for row in rows], dtype=float)
    cached = {(MODEL_SHEET, cell): float(compile_cell(resolver, MODEL_SHEET, cell, len(rows))(x))
              for cell, _, _ in formula_example.MODEL_CELLS}
    return wb, cached


def write_template(model: str, path: str | Path, *, overwrite: bool = False) -> Path:
    """Write the blank template for ``model`` to ``path`` (atomically; never over a file
    that exists unless ``overwrite``)."""
    path = Path(path)
    if path.suffix.lower() != ".xlsx":
        raise OutputError(f"'{path}': a template is an .xlsx file; give a name ending in .xlsx.")
    if path.exists() and not overwrite:
        raise OutputError(f"'{path}' already exists; pass --force to replace it, or choose "
                          "another name.")
    if model == "formula":  # a worked example: a formula model needs its formula to show how
        workbook, cached = build_formula_example()
        save_workbook(workbook, path, cached_values=cached, mark_as_output=False)
    else:
        save_workbook(build_workbook(model), path, mark_as_output=False)
    return path
