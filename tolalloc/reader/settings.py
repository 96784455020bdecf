"""The Settings sheet, the title block and the command line's settings -> :class:`Settings`,
each value read by its key's kind and unit (schema.SETTINGS) and range-checked."""
from __future__ import annotations

import datetime
import math

from dataclasses import dataclass, field
from pathlib import Path

from .. import fits, rv
from ..errors import GeometryError, did_you_mean
from ..iotools import Book, Cell, ReadLimits, Sheet
from ..iotools.xlsx import ExcelError, Unreadable
from ..layout import TITLE_KEYS, Table, review_title_block
from ..project import Settings
from ..schema import (COVER_SHEETS, KEY_HEADER, OUTPUT_FORMULA_HEADER, OUTPUTS_SHEET, SETTINGS,
                      SETTINGS_BY_KEY, SETTINGS_SHEET, TITLE_BLOCK_KEYS, UNIT_SPELLINGS,
                      VALUE_HEADER, normalise, parse_yes_no)
from ..units import LENGTH_UNITS, length_unit
from ..values import NotANumber, parse_number
from .cells import (ReadContext, describe, formula_problem, observe_convention, read_choice,
                    read_number)
from .rows import MAX_LENGTH_MM, MAX_SENSITIVITY


#: the Settings keys RVGeometry.create takes (the schema's Geometry group)
GEOMETRY_KEYS = tuple(s.key for s in SETTINGS if s.group == "Geometry")

#: Settings keys people write for ours
SETTING_SYNONYMS = {"usl": "upper_limit", "upper_spec_limit": "upper_limit",
                    "lsl": "lower_limit", "lower_spec_limit": "lower_limit",
                    "iterations": "samples", "trials": "samples", "runs": "samples",
                    "random_seed": "seed", "unit": "output_unit"}


@dataclass(frozen=True)
class ReadOptions:
    """What the command line adds: a model and limits for a workbook without Settings (or to
    override them), a header mapping file, and the package limits."""

    model: str | None = None
    lower_limit: float | None = None
    upper_limit: float | None = None
    columns: Path | None = None
    limits: ReadLimits = field(default_factory=ReadLimits)
    #: (key, text) pairs of ``--set KEY=VALUE``: any Settings key, read like a Settings cell
    settings: tuple[tuple[str, str], ...] = ()


#: the settings with an option of their own; every other key is given with ``--set KEY=VALUE``
OPTION_OF = {"model": "--model", "lower_limit": "--lower", "upper_limit": "--upper"}


class _CommandLineCell(Cell):
    """A setting given on the command line; problems name the option instead of a cell."""

    @property
    def ref(self) -> str:
        return self.sheet


def _settings_rows(sheet: Sheet, ctx: ReadContext):
    """(key cell, value cell, unit cell or None) per row of a Settings sheet; the header row
    (Key / Value, anywhere in the first rows) is found like a table's."""
    header_row = key_col = value_col = unit_col = None
    for r in sheet.row_numbers()[:20]:
        found = {normalise(c.text): c.column for c in sheet.rows[r].values() if not c.blank}
        key_col = next((found[k] for k in ("key", "parameter", "setting", "name") if k in found), None)
        value_col = found.get("value")
        if key_col is not None and value_col is not None:
            header_row, unit_col = r, found.get("unit")
            break
    if header_row is None:
        ctx.add(sheet.title, f"no header row with {KEY_HEADER} and {VALUE_HEADER} in the first 20 "
                "rows; put the setting names under a 'Key' header and their values under 'Value'")
        return []
    if header_row != 1:
        ctx.note(sheet.title, f"the settings start below row {header_row} (their header row)")
    rows = []
    for r in sheet.row_numbers():
        if r <= header_row:
            continue
        key = sheet.cell(r, key_col)
        if key.blank:
            continue
        rows.append((key, sheet.cell(r, value_col),
                     sheet.cell(r, unit_col) if unit_col is not None else None))
    return rows


def _collect_settings(book: Book, ctx: ReadContext, table: Table | None, options: ReadOptions):
    """key -> value cell, key -> unit cell, and where the settings came from."""
    raw: dict[str, Cell] = {}
    units: dict[str, Cell] = {}
    title = book.find(SETTINGS_SHEET, normalise)
    if title is not None:
        sheet = book.sheet(title)
        observe_convention(ctx, sheet)
        for key_cell, value_cell, unit_cell in _settings_rows(sheet, ctx):
            key = normalise(key_cell.value)
            key = SETTING_SYNONYMS.get(key, key)
            if key not in SETTINGS_BY_KEY:
                ctx.add(key_cell.ref, f"unknown setting '{key_cell.value}'"
                        f"{did_you_mean(key, SETTINGS_BY_KEY)}; see the Instructions sheet for the "
                        "keys")
                continue
            if key in raw:
                ctx.add(key_cell.ref, f"the setting '{key}' is given twice (first at "
                        f"{raw[key].ref}); keep one")
                continue
            raw[key] = value_cell
            if unit_cell is not None and not unit_cell.blank:
                units[key] = unit_cell
        if table is not None and table.title:
            for key, (cell, label) in table.title.items():
                if key in raw and not raw[key].blank:
                    ctx.note(cell.ref, f"the title block's {label!r} is not read: the Settings "
                             f"sheet gives {key} at {raw[key].ref}")
                elif key == "length_unit":
                    ctx.title_unit = (cell, label)  # a unit legend (table._unit_legend)
                else:
                    ctx.warnings.append(f"{cell.ref}: the title block's {label!r} = "
                                        f"{cell.text!r} is not read: the workbook has a "
                                        f"Settings sheet, and it gives no {key}; add {key} "
                                        "there")
    else:
        where = table.sheet.title if table is not None else str(book.path)
        ctx.note(where, "the workbook has no Settings sheet: settings come from the title block "
                 "above the table, the command line and the defaults")
        if table is not None:
            for key, (cell, label) in table.title.items():
                raw[key] = cell
                ctx.note(cell.ref, f"{key} from the title block ({label!r} = {cell.text!r})")
    _sheet_title_block(book, ctx, table, raw)
    overrides = {"model": options.model, "lower_limit": options.lower_limit,
                 "upper_limit": options.upper_limit}
    given: dict[str, str] = {key: OPTION_OF[key] for key, value in overrides.items()
                             if value is not None}
    for written, text in options.settings:
        key = normalise(written)
        key = SETTING_SYNONYMS.get(key, key)
        option = f"--set {written}={text}"
        if key not in SETTINGS_BY_KEY:
            ctx.add(option, f"unknown setting '{written}'{did_you_mean(key, SETTINGS_BY_KEY)}; "
                    "see the Instructions sheet of a template for the keys")
        elif key in given:
            ctx.add(option, f"the setting '{key}' is given twice on the command line (also "
                    f"{given[key]}); keep one")
        else:
            given[key] = option
            overrides[key] = text
    for key, value in overrides.items():
        if value is None:
            continue
        if key in raw and not raw[key].blank:
            ctx.warnings.append(f"{raw[key].ref}: the command line's {key} {value!r} replaces the "
                                f"workbook's {raw[key].text!r}")
        raw[key] = _CommandLineCell(given[key], 0, 0, value)
        units.pop(key, None)
    return raw, units, title is not None


def _sheet_title_block(book: Book, ctx: ReadContext, table: Table | None,
                       raw: dict[str, Cell]) -> None:
    """The review keys the Settings leave blank, from the sheet's own title block (the
    table's sheet outside the table, and a cover sheet, schema.COVER_SHEETS), each said with
    its cell; a key the Settings give wins, and a title block that says otherwise is a
    warning. A formula or an error value is not read (a title block is typed text; =TODAY()
    would date the review by the day the file was opened), nor a key given twice differently."""
    sheets = [(table.sheet, table)] if table is not None else []
    covers = {normalise(name) for name in COVER_SHEETS}
    sheets += [(book.sheet(title), None) for title in book.titles
               if normalise(title) in covers and (table is None or title != table.sheet.title)]
    found: dict[str, list[tuple[str, Cell, str]]] = {}
    for sheet, around in sheets:
        for key, label, cell in review_title_block(sheet, around):
            if cell.formula is not None:
                ctx.warnings.append(f"{cell.ref}: the title block's {label!r} is a formula "
                                    f"({cell.formula}), not read: type the {key} it stands "
                                    f"for, or set {key} in the Settings")
            elif isinstance(cell.value, (ExcelError, Unreadable)):
                ctx.warnings.append(f"{cell.ref}: the title block's {label!r} holds "
                                    f"{cell.value}, not read; type the {key} or set it in the "
                                    "Settings")
            else:
                found.setdefault(key, []).append((label, cell, _written(cell)))
    for key in TITLE_BLOCK_KEYS:
        entries = found.get(key, [])
        given = raw.get(key)
        if given is not None and not given.blank:
            for label, cell, text in entries:
                if text != _written(given):
                    ctx.warnings.append(f"{cell.ref}: the title block's {label!r} = {text!r} "
                                        f"differs from the Settings' {key} = "
                                        f"{_written(given)!r} ({given.ref}); the report shows "
                                        "the Settings'")
            continue
        if len({text for _, _, text in entries}) > 1:
            listed = ", ".join(f"{label!r} = {text!r} ({cell.ref})"
                               for label, cell, text in entries)
            ctx.warnings.append(f"{entries[0][1].ref}: the title block gives {key} more than "
                                f"once, differently: {listed}; none is read: set {key} in the "
                                "Settings")
        elif entries:
            label, cell, text = entries[0]
            raw[key] = Cell(cell.sheet, cell.row, cell.column, text)
            ctx.note(cell.ref, f"{key} from the sheet's title block ({label!r} = {text!r}); "
                     "the Settings give none")


def _written(cell: Cell) -> str:
    """A text setting as a person reads its cell: a date as 2026-01-02 (with its time when it
    has one), anything else as its text."""
    value = cell.value
    if isinstance(value, datetime.datetime):
        return (value.date().isoformat() if value.time() == datetime.time()
                else value.isoformat(" ", "minutes"))
    if isinstance(value, datetime.date):
        return value.isoformat()
    return cell.text


def read_settings(book: Book, ctx: ReadContext, table: Table | None, options: ReadOptions,
                   known_rv_ids: bool, outputs: bool = False):
    raw, units, has_sheet = _collect_settings(book, ctx, table, options)
    cells = {k: c.ref for k, c in raw.items()}

    def where(key: str) -> str:
        return cells.get(key, SETTINGS_SHEET if has_sheet else str(book.path))

    model = None
    if "model" not in raw or raw["model"].blank:
        if has_sheet:
            ctx.add(where("model"), "the setting 'model' is required; set it to rv-reducer or "
                    "linear")
        elif known_rv_ids:
            ctx.problems.append(f"{book.path}: the table lists RV reducer contributors but the "
                                "workbook has no Settings sheet with the reducer geometry; add one "
                                "(tolalloc new rv-reducer gives a template) or run with --model "
                                "linear to treat the rows as a linear stack")
        else:
            model = "linear"
            ctx.note(str(book.path), "model linear (the default without a Settings sheet; "
                     "--model says otherwise)")
    else:
        model = read_choice(raw["model"], ctx, SETTINGS_BY_KEY["model"].choices, "model")
    if model is None:
        return None, None, "mm", "auto"

    declared = raw.get("output_unit")
    output_text = declared.text if declared is not None and not declared.blank else "mm"
    values: dict[str, object] = {}
    values["model"] = model
    for spec in SETTINGS:
        if spec.key == "model":
            continue
        cell = raw.get(spec.key)
        given = cell is not None and not cell.empty
        unit = spec.unit_for(model, output_text)
        if given and model not in spec.models:
            ctx.warnings.append(f"{cell.ref}: the setting '{spec.key}' applies to "
                                f"{' and '.join(spec.models)} models only and is ignored")
            values[spec.key] = spec.default
            continue
        if not given and outputs and spec.key in ("lower_limit", "upper_limit"):
            # an Outputs sheet gives every output its window: the Settings' is not needed
            values[spec.key] = -math.inf if spec.key == "lower_limit" else math.inf
            continue
        if not given:
            if model in spec.required:
                what = (f"the setting '{spec.key}' ({spec.description}"
                        f"{', ' + unit if unit else ''}) is required for "
                        f"{'an' if model[0] in 'aeiour' else 'a'} {model} model")
                if has_sheet:
                    fix = "fill in its Value" if cell is not None else f"add a row with Key '{spec.key}'"
                else:
                    option = OPTION_OF.get(spec.key, f"--set {spec.key}=VALUE")
                    label = (f", write '{TITLE_KEYS[spec.key][0].capitalize()}' and its value "
                             "above the table" if spec.key in TITLE_KEYS else "")
                    fix = f"give {option} on the command line{label}, or add a Settings sheet"
                ctx.add(where(spec.key), f"{what}; {fix}")
            values[spec.key] = spec.default
            continue
        values[spec.key] = _setting_value(spec, cell, units.get(spec.key), unit, ctx)
    if values.get("general_tolerance"):
        written = values["general_tolerance"]
        general = fits.parse_general_class(written, bare=True)
        if general is None:
            ctx.add(where("general_tolerance"), f"{written!r} is not a general tolerance class "
                    "of ISO 2768-1; write ISO 2768-f, ISO 2768-m, ISO 2768-c or ISO 2768-v")
        else:
            ctx.general = (general, written, where("general_tolerance"))
    for key in ctx.hidden:
        if values.get(key):
            ctx.hidden[key] = (values[key], cells.get(key))
    _check_settings(values, cells, model, ctx)
    output_given = "output_unit" in raw and not raw["output_unit"].empty
    if model == "rv-reducer":
        output_unit = "arcmin"
    elif not output_given and values.get("length_unit"):
        output_unit = values["length_unit"]
        ctx.note(where("length_unit"), f"the output and its limits take the length unit, "
                 f"{output_unit} (set output_unit to say otherwise)")
    else:
        output_unit = _output_unit(values.get("output_unit"))
    sheet_unit = values.get("length_unit")
    if sheet_unit is None:
        sheet_unit = output_unit if output_unit in LENGTH_UNITS else "mm"
        if sheet_unit != "mm":
            ctx.warnings.append(f"{where('output_unit')}: lengths without a unit (Nominal, "
                                f"bands, limits) are read in {sheet_unit}, the output unit, "
                                "not mm; set length_unit to say otherwise")
    geometry = {k: values[k] for k in GEOMETRY_KEYS if values.get(k) is not None}
    if model == "rv-reducer" and not ctx.problems:
        try:
            rv.RVGeometry.create(**geometry, where=cells)
        except GeometryError as error:
            ctx.problems.extend(error.problems)
    convention = values.get("band_convention") or "auto"
    if ctx.problems:
        return None, model, sheet_unit, convention
    plain = {k: values[k] for k in (
        "equidistant_modification", "shift_modification", "kn", "stagger_angle", "max_preload",
        "stagger_fraction", "method", "criterion", "yield_target", "joint_yield_target",
        "optimise_profile",
        "profile_target", "profile_points", "min_modification_backlash", "yield_method",
        "samples", "seed", "max_seconds", "rare_yield", "sobol", "output_formula",
        "output_cell", "group_correlation")}
    for key in ("optimise_profile", "rare_yield", "sobol"):
        plain[key] = plain[key] in (True, "yes")
    formula_cell = raw.get("output_formula")
    if formula_cell is not None and formula_cell.formula is not None:
        plain["output_formula"] = formula_cell.formula  # typed as a formula in Excel: its text
    if model == "formula" and outputs and (plain["output_formula"] or plain["output_cell"]):
        ctx.add(where("output_formula" if plain["output_formula"] else "output_cell"),
                f"this workbook has an {OUTPUTS_SHEET} sheet: each output's formula is in its "
                f"{OUTPUT_FORMULA_HEADER} column there; remove output_formula and output_cell "
                "from the Settings")
        return None, model, sheet_unit, convention
    if model == "formula" and not outputs \
            and bool(plain["output_formula"]) == bool(plain["output_cell"]):
        ctx.add(where("output_formula" if "output_formula" in raw else "output_cell"),
                "a formula model needs exactly one of output_formula (the formula over the "
                "contributor IDs) and output_cell (the cell that holds it, e.g. Model!B7)")
        return None, model, sheet_unit, convention
    title_block = {k: str(values[k]) for k in TITLE_BLOCK_KEYS if values.get(k)}
    settings = Settings(model=model, upper_limit=values["upper_limit"],
                        lower_limit=values["lower_limit"], output_unit=output_unit,
                        geometry=geometry, cells=cells, title_block=title_block, **plain)
    return settings, model, sheet_unit, convention


def _output_unit(text) -> str:
    """The linear output unit: a length spelling made canonical ('µm' -> 'um'), a note in
    trailing brackets left out as in every key and choice ('in (inches)' -> 'in'; it was read
    as a unit that is not a length, 25.4 times off), else the text."""
    if text in (None, ""):
        return "mm"
    found = length_unit(str(text)) or length_unit(normalise(text))
    return found if found is not None else str(text).strip()


def _setting_value(spec, cell: Cell, unit_cell: Cell | None, unit: str, ctx: ReadContext):
    expected = spec.description[0].lower() + spec.description[1:] + (f" in {unit}" if unit else "")
    if spec.kind in ("number", "integer"):
        found = read_number(cell, ctx, expected if spec.kind == "number"
                        else f"a whole number: {spec.description}", integer=spec.kind == "integer",
                        unit_ok=True)
        if found is None:
            return None
        number, written = found
        number = _convert_setting(spec.key, number, written or (
            unit_cell.text if unit_cell is not None else None), unit, cell, unit_cell, ctx)
        if number is None:
            return None
        if spec.kind == "integer":
            if number != int(number):
                ctx.add(cell.ref, f"{number:g} is not a whole number; expected a whole number: "
                        f"{spec.description}")
                return None
            return int(number)
        return number
    if spec.kind == "choice":
        return read_choice(cell, ctx, spec.choices, spec.key)
    if spec.kind == "yes-no":
        flag = None if formula_problem(cell, ctx) else parse_yes_no(cell.value)
        if flag is None and cell.value is not None:
            ctx.add(cell.ref, f"{describe(cell.value)} is not yes or no; write yes or no")
        return flag
    if spec.kind == "fraction":
        if formula_problem(cell, ctx):
            return None
        fraction = _fraction(cell, ctx)
        if fraction is None or not 0.0 < fraction < 1.0:
            if cell.value is not None:
                ctx.add(cell.ref, f"{describe(cell.value)} is not a fraction between 0 and 1; "
                        "write it as 0.9973 or 99.73%")
            return None
        return fraction
    return _written(cell)


def _fraction(cell: Cell, ctx: ReadContext) -> float | None:
    """``0.9973``, ``'99.73%'``, ``'99,73 %'`` or ``99.73`` (percent when > 1)."""
    value = cell.value
    if isinstance(value, bool) or isinstance(value, (ExcelError, Unreadable)):
        return None
    if isinstance(value, (int, float)):
        number = float(value)
        return number / 100.0 if number > 1.0 else number
    try:
        parsed = parse_number(str(value), convention=ctx.convention)
    except NotANumber:
        return None
    if parsed.unit not in (None, "%"):
        return None
    return parsed.value / 100.0 if parsed.unit == "%" or parsed.value > 1.0 else parsed.value


def _convert_setting(key: str, number: float, written: str | None, unit: str, cell: Cell,
                     unit_cell: Cell | None, ctx: ReadContext) -> float | None:
    """A setting in its own unit: lengths are converted from any length unit written with them;
    other units must be the key's own (tolalloc converts no angle)."""
    if not written or not unit:
        return number
    if unit == "mm" and length_unit(written) is not None:
        return number * LENGTH_UNITS[length_unit(written)]
    given = written.strip()
    if given.lower() in UNIT_SPELLINGS.get(unit, (unit,)) or given == unit or (
            length_unit(given) is not None and length_unit(given) == length_unit(unit)):
        return number
    where = unit_cell.ref if unit_cell is not None and not unit_cell.blank else cell.ref
    ctx.add(where, f"{key} is in {unit}, not '{given}'; convert the value to {unit} or clear the "
            "Unit cell")
    return None


def _check_settings(values: dict, cells: dict[str, str], model: str, ctx: ReadContext) -> None:
    """Range checks that span one or more settings."""
    def where(key: str) -> str:
        return cells.get(key, SETTINGS_SHEET)

    lower, upper = values.get("lower_limit"), values.get("upper_limit")
    if lower is not None and upper is not None and not lower < upper:
        ctx.add(where("lower_limit" if "lower_limit" in cells else "upper_limit"),
                f"lower_limit {lower:g} must be below upper_limit {upper:g}; the acceptance "
                "window is [lower_limit, upper_limit]")
    for key in ("lower_limit", "upper_limit"):
        problem = limit_problem(key, values.get(key))
        if problem:
            ctx.add(where(key), problem)
    for key, minimum, text in (("samples", 1, "at least 1"), ("seed", 0, "0 or more"),
                               ("profile_points", 3, "at least 3"),
                               ("stagger_angle", 0, "0 or more arcmin"),
                               ("max_preload", 0, "0 or more arcmin")):
        value = values.get(key)
        if value is not None and value < minimum:
            ctx.add(where(key), f"{key} is {value:g}; expected {text}")
    for key, maximum, why in (
            ("samples", MAX_SAMPLES, "at about 3e7 samples/s per core that is days of work; "
             "1e6 samples resolve a yield of 99.99 %"),
            ("profile_points", MAX_PROFILE_POINTS, "the optimiser needs only a few hundred points "
             "over [0, pi]"),
            ("seed", 2 ** 128 - 1, "numpy seeds are at most 128 bits")):
        value = values.get(key)
        if value is not None and value > maximum:
            ctx.add(where(key), f"{key} is {value:,.0f}, more than {maximum:,.0f}; {why}")
    if values.get("max_seconds") is not None and not values["max_seconds"] > 0:
        ctx.add(where("max_seconds"), f"max_seconds is {values['max_seconds']:g}; expected a "
                "time above 0 s (the longest the Monte Carlo may run, e.g. 600)")
    if model == "formula" and values.get("yield_method") in ("exact", "both"):
        ctx.add(where("yield_method"), "the exact method convolves a linear stack; a formula "
                "model's yield comes from the Monte Carlo of the formula itself: set "
                "yield_method to monte-carlo")
    d_rrp, d_rp = values.get("equidistant_modification"), values.get("shift_modification")
    if model == "rv-reducer" and d_rrp is not None and d_rp is not None and d_rrp < d_rp:
        ctx.add(where("equidistant_modification"),
                f"equidistant_modification {d_rrp:g} mm is below shift_modification {d_rp:g} mm, "
                f"so the tip and root interfere (Delta(0) = d_rrp - d_rp = {d_rrp - d_rp:.4g} mm "
                "< 0, docs/model.md, Stage 2); choose d_rrp >= d_rp")
    if values.get("profile_target") is not None and values["profile_target"] < 0:
        ctx.add(where("profile_target"), "profile_target must be 0 or more mm")


#: beyond this a window limit is refused (a Cp over the window of 1e308 was inf and the
#: results workbook refused it): a row's largest length (MAX_LENGTH_MM) times its largest
#: sensitivity
MAX_LIMIT = MAX_LENGTH_MM * MAX_SENSITIVITY

def limit_problem(what: str, value: float | None) -> str | None:
    """Why the window limit ``what`` = ``value`` is refused (beyond MAX_LIMIT either way; an
    infinite limit is an open side), or None."""
    if value is not None and math.isfinite(value) and abs(value) > MAX_LIMIT:
        return (f"{what} {value:g} is beyond any output tolalloc computes with (at most "
                f"{MAX_LIMIT:g} either way); check the value and its unit")
    return None


#: beyond this a sample count is refused whatever max_seconds allows (tolalloc.budget
#: estimates the time of the counts below it)
MAX_SAMPLES = 10 ** 12

MAX_PROFILE_POINTS = 100_000
