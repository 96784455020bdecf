"""One row of the contributors table -> a :class:`~tolalloc.stack.Contributor`: its ID and
units, its band (:mod:`.bands`), its fields, sensitivity, quantity and shift, and the row's
own consistency checks."""
from __future__ import annotations

import math
import unicodedata

from .. import gdt, rv
from ..iotools import Cell
from ..layout import Table
from ..schema import COLUMNS, RV_STAGES, parse_yes_no, rv_stage, split_bracket
from ..stack import Contributor
from ..units import LENGTH_UNITS, length_unit
from .bands import PERCENT, BandReader
from .cells import (ReadContext, bad_value, clean_id, describe, formula_problem, read_choice,
                    read_number)


#: symbols that the paper and the corrected model (docs/model.md 3) use for two different things
AMBIGUOUS_SYMBOLS = {
    "d_rrp": ("pin_radius_error", "the pin radius error δrrp of the paper's Table 1",
              "the equidistant modification d_rrp of docs/model.md 3.1 (a Setting, "
              "equidistant_modification; its error is equidistant_modification_error, d_Drrp)"),
    "d_rp": ("pin_circle_radius_error", "the pin centre circle radius error δrp of the paper's "
             "Table 1", "the shift modification d_rp of docs/model.md 3.1 (a Setting, "
             "shift_modification; its error is shift_modification_error, d_Drp)"),
}


class RowReader(BandReader):
    """One table row -> a Contributor, every problem noted with its cell."""

    def __init__(self, table: Table, model: str, sheet_unit: str, header_units: dict,
                 factor: float | None, magnitudes: bool, ctx: ReadContext):
        super().__init__(table, sheet_unit, header_units, magnitudes, ctx)
        self.model, self.factor = model, factor
        self.seen: dict[str, tuple[str, str]] = {}
        #: row -> (Qty, its cell) of the rows of more than one part
        self.quantities: dict[int, tuple[int, str]] = {}
        #: read as a supplier's rows joining a base design (the design says how many parts)
        self.rows_only = False
        #: an Outputs sheet gives each output's sensitivities: the Sensitivity may be blank
        self.outputs = False
        #: the IDs of the rows read without a Distribution (uniform, the default)
        self.uniform: list[str] = []
        #: row Unit -> the Nominal cells read in the sheet's length unit, not in that Unit
        self.nominal_in_sheet_unit: dict[str, list[str]] = {}

    def read(self, r: int) -> Contributor | None:
        ctx = self.ctx
        start = len(ctx.problems)
        id_cell = self.cell(r, "id") if "id" in self.table.columns else self.cell(r, "description")
        if formula_problem(id_cell, ctx) or bad_value(id_cell, ctx, "an ID"):
            return None
        if id_cell.blank:
            ctx.add(id_cell.ref, "the row has values but no ID; give every contributor a unique "
                    "ID or clear the row")
            return None
        written = id_cell.text
        name = clean_id(written)
        if name != written.strip():
            ctx.note(id_cell.ref, f"the ID {written!r} holds invisible or compatibility characters; "
                     f"read as {name!r}")
        if not name:
            ctx.add(id_cell.ref, "the ID is made only of invisible characters; type a visible ID")
            return None
        # units: the row's Unit for deviations, the header's per column, the sheet's for sizes
        row_unit = None
        unit_cell = self.cell(r, "unit")
        if not unit_cell.blank and not formula_problem(unit_cell, ctx):
            row_unit = length_unit(unit_cell.text)
            if row_unit is None:
                ctx.add(unit_cell.ref, f"unknown unit {unit_cell.text!r}; expected mm, um (µm), "
                        "in or mil")
        for field_name, header_unit in self.header_units.items():
            spec = self.table.columns[field_name].spec
            if row_unit is not None and header_unit not in (None, row_unit, PERCENT) \
                    and spec.kind == "length":
                ctx.add(unit_cell.ref, f"the row's Unit {row_unit} disagrees with the header "
                        f"'{self.table.columns[field_name].header.value}'; clear one of them")
        legend = self.ctx.legend
        # the unit the row's band is shown in (and its cost widths are taken in)
        deviation_units = ((self.header_units.get(n) or legend.get(n)) for n in (
            "lower", "upper", "tol_minus", "tol_plus", "tolerance")
            if self.header_units.get(n) != PERCENT)
        shown_unit = row_unit or next((unit for unit in deviation_units if unit),
                                      self.sheet_unit)

        def unit_of(field_name: str) -> str:
            spec = self.table.columns[field_name].spec if field_name in self.table.columns else None
            if field_name in self.header_units:
                return self.header_units[field_name]
            if spec is not None and spec.kind == "size":
                return legend.get(field_name, self.sheet_unit)
            return row_unit or legend.get(field_name) or self.sheet_unit

        # one contributor, one row: the same ID in any case, or an alias of a known ID
        model_id = rv.resolve_known_id(name) if self.model == "rv-reducer" else None
        key = f"model:{model_id}" if model_id else name.casefold()
        if key in self.seen:
            if model_id and self.seen[key][1] != name:
                ctx.add(id_cell.ref, f"'{name}' is the same contributor as the one at "
                        f"{self.seen[key][0]} ({model_id}); keep one row")
            else:
                ctx.add(id_cell.ref, f"duplicate ID '{name}' (first at {self.seen[key][0]}); IDs "
                        "must be unique")
        self.seen.setdefault(key, (id_cell.ref, name))
        fields: dict[str, object] = {}
        nominal_class = self.nominal_class(r)
        if nominal_class is not None:
            nominal = nominal_class[1].size if nominal_class[1] is not None else None
        else:
            nominal = self.length(r, "nominal", unit_of("nominal"), "the nominal size") \
                if "nominal" in self.table.columns else None
        if row_unit is not None and row_unit != self.sheet_unit and "nominal" not in self.header_units \
                and nominal and nominal_class is None:
            self.nominal_in_sheet_unit.setdefault(row_unit, []).append(self.cell(r, "nominal").ref)
        band = self.band(r, name, nominal, unit_of, shown_unit, nominal_class)
        if band is None and len(ctx.problems) == start:
            return None
        if band is not None:
            lower, upper, nominal, written = band
            fields.update(lower=lower, upper=upper, band_written=written)
        if nominal is not None:
            fields["nominal"] = nominal
        for spec in COLUMNS:
            if spec.field in ("id", "unit", "lower", "upper", "nominal") \
                    or spec.field not in self.table.columns:
                continue
            c = self.cell(r, spec.field)
            if c.empty or formula_problem(c, ctx):
                continue
            expected = spec.description.lower()
            if spec.kind == "length":
                unit = unit_of(spec.field)
                fields[spec.field] = self.length(r, spec.field, unit, expected)
            elif spec.kind == "number":
                found = read_number(c, ctx, expected)
                fields[spec.field] = None if found is None else found[0]
            elif spec.kind == "choice":
                fields[spec.field] = None if _spread_in_brackets(c, ctx) else read_choice(
                    c, ctx, spec.choices, spec.header.lower())
            elif spec.kind == "shift":
                fields[spec.field] = _shift(c, ctx)
            elif spec.kind == "yes-no":
                flag = parse_yes_no(c.value)
                if flag is None:
                    ctx.add(c.ref, f"{describe(c.value)} is not yes or no; write yes or no")
                fields[spec.field] = flag
            else:
                fields[spec.field] = c.text
        self.frame_law(r, fields)
        self.sensitivity(r, name, fields)
        self.quantity(r, name, model_id, fields)
        scale = LENGTH_UNITS[shown_unit]
        _apply_shift(fields, lambda n: self.cell(r, n), shown_unit, scale, ctx)
        _check_row(fields, lambda n: self.cell(r, n), shown_unit, scale, ctx)
        stage = str(fields.get("stage") or "")
        if self.model == "rv-reducer":  # accept 2, 2.0, 'stage 2', 'Stage2'
            stage = rv_stage(stage)
            stage = _rv_stage(name, model_id, stage, fields, self.cell(r, "stage"), id_cell, ctx)
        elif self.model == "formula" and fields.get("sensitivity") is not None:
            ctx.warnings.append(f"{self.cell(r, 'sensitivity').ref}: the Sensitivity of '{name}' "
                                "is ignored: a formula model takes each sensitivity from the "
                                "formula (its derivative at the nominal)")
            fields["sensitivity"] = None
        elif self.model == "linear" and fields.get("sensitivity") is None \
                and len(ctx.problems) == start and not self.outputs:
            where = self.cell(r, "sensitivity") if "sensitivity" in self.table.columns \
                else self.cell(r, "direction") if "direction" in self.table.columns else id_cell
            ctx.add(where.ref, f"'{name}' needs a Sensitivity in a linear model: +1 if the "
                    "dimension adds to the output, -1 if it subtracts (or a Direction column of "
                    "+ and -)")
        if len(ctx.problems) > start or band is None:
            return None
        cost_model = fields.pop("cost_model", None) or "reciprocal-power"
        locked = bool(fields.pop("locked", False))
        distribution = fields.pop("distribution", None)
        if distribution is None:  # said once for all such rows (table.read_contributors)
            self.uniform.append(name)
        distribution = distribution or "uniform"
        fields.pop("stage", None)
        return Contributor(id=name, model_id=model_id, stage=stage, unit=shown_unit,
                           cost_model=cost_model, locked=locked, distribution=distribution, row=r,
                           **{k: v for k, v in fields.items() if v is not None})

    def quantity(self, r: int, name: str, model_id: str | None, fields: dict) -> None:
        """The row's Qty: a whole number of identical parts, 1 or more (blank: 1)."""
        if "quantity" not in self.table.columns:
            return
        ctx, cell = self.ctx, self.cell(r, "quantity")
        if cell.empty or formula_problem(cell, ctx):
            return
        expected = "a whole number of identical parts, 1 or more (blank: 1)"
        found = read_number(cell, ctx, expected)
        if found is None:
            return
        n = found[0]
        if n != int(n) or n < 1:
            ctx.add(cell.ref, f"Qty {n:g} is not a number of parts; expected {expected}")
            return
        n = int(n)
        if n == 1:
            return
        if n > MAX_QUANTITY:
            ctx.add(cell.ref, f"Qty {n:,} is more than {MAX_QUANTITY:,} parts in one chain; check "
                    "the value")
        elif self.rows_only:
            ctx.add(cell.ref, f"Qty {n}: a supplier's rows give bands only; how many of '{name}' "
                    "the stack holds is the base design's Qty: clear it here")
        elif self.model == "formula":
            ctx.add(cell.ref, f"Qty {n}: a formula model reads each contributor once, through its "
                    f"cell in the formula, so a Qty cannot say how often '{name}' counts; give "
                    f"each of the {n} parts a row of its own (e.g. {name}_1 .. {name}_{n}) and "
                    "use each in the formula, or clear the Qty")
        elif model_id is not None:
            ctx.add(cell.ref, f"Qty {n}: '{name}' is a contributor of the RV model, which counts it "
                    "once (the number of pins is pin_count); clear the Qty")
        else:
            self.quantities[r] = (n, cell.ref)

    def frame_law(self, r: int, fields: dict) -> None:
        """A GD&T row's law (the radial law where the row gives no Distribution, Cp or Cpk,
        tolalloc.gdt) and what was read, in the notes."""
        frame = self.frames.pop(r, None)
        if frame is None:
            return
        spec, limits, ref = frame
        own = None if all(fields.get(k) is None for k in ("distribution", "cp", "cpk")) \
            else fields.get("distribution") or "uniform"
        law = gdt.equivalent(spec, None if limits is None else limits[:2], own)
        if own is None and law.distribution is not None:
            fields.update(distribution=law.distribution, cp=law.cp, sigma_floor=law.sigma_floor)
        said = law.note
        if limits is not None and limits[2] is not None:
            mmc, lmc = (limits[0], limits[1]) if limits[2] else (limits[1], limits[0])
            vc = gdt.virtual_condition(spec.tolerance, mmc, lmc, spec.modifier, limits[2])
            rc = gdt.resultant_condition(spec.tolerance, mmc, lmc, spec.modifier, limits[2])
            said += (f"; the {'hole' if limits[2] else 'shaft'}'s virtual condition Ø{vc:.6g}, "
                     f"resultant condition Ø{rc:.6g}")
        self.ctx.note(ref, said)

    def sensitivity(self, r: int, name: str, fields: dict) -> None:
        """Sensitivity (converted to output unit per mm) and / or Direction."""
        ctx = self.ctx
        direction = None
        if "direction" in self.table.columns:
            cell = self.cell(r, "direction")
            if not cell.empty and not formula_problem(cell, ctx):
                text = unicodedata.normalize("NFKC", cell.text).replace("−", "-")  # ＋ －
                direction = {"+": 1.0, "-": -1.0, "+1": 1.0, "-1": -1.0, "1": 1.0, "plus": 1.0,
                             "minus": -1.0, "add": 1.0, "subtract": -1.0}.get(text.lower())
                if direction is None:
                    ctx.add(cell.ref, f"{describe(cell.value)} is not a direction; write + or - "
                            "(or +1 / -1)")
        given = fields.get("sensitivity")
        if given is not None and self.factor is not None:
            fields["sensitivity"] = given * self.factor
        if direction is not None:
            if given is not None:
                if math.copysign(1.0, given) != direction:
                    ctx.add(self.cell(r, "direction").ref, f"the Direction {self.cell(r, 'direction').text} "
                            f"disagrees with the Sensitivity {given:g} of '{name}'; clear one")
            elif self.factor is not None:
                fields["sensitivity"] = direction * self.factor


_SHIFT_WORDS = {"up": 1.0, "+": 1.0, "upper": 1.0, "high": 1.0, "toward upper": 1.0,
                "large": 1.0, "down": -1.0, "-": -1.0, "lower": -1.0, "low": -1.0,
                "toward lower": -1.0, "small": -1.0}


def _shift(cell: Cell, ctx: ReadContext):
    """A Shift cell: +1.0 / -1.0 for a word or sign, ('offset', value in the cell's units) for a
    number, None for a problem (noted)."""
    if isinstance(cell.value, str):
        text = clean_id(cell.value).lower().replace("−", "-")
        if text in _SHIFT_WORDS:
            return _SHIFT_WORDS[text]
        if text in ("both", "unknown", "?", "n/a"):
            return None
    found = read_number(cell, ctx, "up, down or the signed mean offset from the band centre")
    return None if found is None else ("offset", found[0])


def _apply_shift(fields: dict, cell, unit: str, scale: float, ctx: ReadContext) -> None:
    """Turn a numeric Shift (the mean offset from the band centre, in the row's unit) into the
    direction and Cpk (docs/model.md, 6.5): sigma = w / (6 Cp) (Cp = 1 when
    blank), Cpk = (w/2 - |offset|) / (3 sigma); a given Cpk must agree. An offset of exactly
    1 that would leave the band is the sign +1 / -1."""
    shift = fields.get("shift_direction")
    if not isinstance(shift, tuple):
        return
    offset = shift[1] * scale
    lower, upper = fields.get("lower"), fields.get("upper")
    where = cell("shift_direction").ref
    if lower is None or upper is None:
        fields["shift_direction"] = None
        return
    half = 0.5 * (upper - lower)
    if abs(offset) >= half:
        if abs(shift[1]) == 1.0:
            fields["shift_direction"] = shift[1]
            ctx.note(where, f"Shift {shift[1]:+g} read as the direction "
                     f"{'up' if shift[1] > 0 else 'down'} (an offset of 1 {unit} would leave the band)")
            return
        ctx.add(where, f"the mean offset {shift[1]:g} {unit} reaches beyond half the band "
                f"({half / scale:g} {unit}); give an offset inside the band, or up / down")
        fields["shift_direction"] = None
        return
    fields["shift_direction"] = (1.0 if offset > 0 else -1.0) if offset else None
    if (fields.get("distribution") or "uniform") not in ("normal", "truncated-normal"):
        ctx.add(where, "a mean offset needs Distribution normal (the offset moves a normal "
                "process inside its band); set the Distribution or clear the Shift")
        return
    cp = fields.get("cp") or 1.0
    sigma = (upper - lower) / (6.0 * cp)
    cpk = (half - abs(offset)) / (3.0 * sigma)
    given = fields.get("cpk")
    if given is not None and not math.isclose(given, cpk, rel_tol=1e-3):
        ctx.add(where, f"the offset {shift[1]:g} {unit} gives Cpk {cpk:.4g} with Cp {cp:g}, but the "
                f"row's Cpk is {given:g}; give one of the two")
        return
    if fields.get("cp") is None:
        fields["cp"] = cp
        ctx.note(where, f"the offset {shift[1]:g} {unit} is read with Cp 1 (the band is +-3 "
                 f"sigma): Cpk {cpk:.4g}")
    fields["cpk"] = cpk


def _rv_stage(name, model_id, stage, fields, stage_cell, id_cell, ctx: ReadContext) -> str:
    """The stage of an RV row: the catalogue's for known IDs, 1-3 from the sheet otherwise."""
    if model_id is not None:
        known = str(rv.KNOWN_BY_ID[model_id].stage)
        if stage and stage != known:
            ctx.add(stage_cell.ref, f"'{name}' belongs to stage {known} in the RV model, not "
                    f"{stage}; correct the Stage or clear it")
        return known
    if fields.get("sensitivity") is None:
        ambiguous = AMBIGUOUS_SYMBOLS.get(name)
        if ambiguous:
            ctx.add(id_cell.ref, f"'{name}' means two things: {ambiguous[1]}, or {ambiguous[2]}; "
                    f"write {ambiguous[0]} for the first, or give the row a Sensitivity and Stage "
                    "of its own")
        else:
            ctx.add(id_cell.ref, f"'{name}' is not a contributor the RV model knows"
                    f"{suggest_rv_id(name)}; give it a Sensitivity (arcmin per mm) and a Stage, or "
                    "use a known ID (see the Instructions sheet)")
    if stage not in RV_STAGES:
        ctx.add(stage_cell.ref, f"'{name}' needs a Stage of 1, 2 or 3 (got {stage or 'nothing'}); "
                "custom RV contributors must say which stage they belong to")
    return stage


def suggest_rv_id(name: str) -> str:
    """`` (did you mean 'x'?)`` only where 'x' means the same physical quantity: a near spelling
    of a canonical ID, or a symbol written with the same letters in the same case. Symbols that
    differ only in case (δRrp, pin hole radius; δrrp, pin radius) are different quantities."""
    import difflib

    canonical = [c.id for c in rv.RV_CONTRIBUTORS]
    match = difflib.get_close_matches(name.lower(), canonical, n=1, cutoff=0.8)
    if match:
        return f" (did you mean '{match[0]}'?)"

    def letters(text: str) -> str:
        return "".join(ch for ch in text if ch.isalnum())

    for known in rv.RV_CONTRIBUTORS:
        for alias in known.aliases:
            if letters(alias) == letters(name):
                return f" (did you mean '{alias}', {known.id}?)"
    return ""


def _check_row(fields: dict, cell, unit: str, scale: float, ctx: ReadContext) -> None:
    """Per-row consistency of distribution, capability, envelope, cost and magnitudes."""
    distribution = fields.get("distribution") or "uniform"
    cp, cpk = fields.get("cp"), fields.get("cpk")
    for header, value in (("Cp", cp), ("Cpk", cpk)):
        if value is None:
            continue
        if distribution not in ("normal", "truncated-normal"):
            ctx.add(cell(header.lower()).ref, f"{header} is given but the Distribution is "
                    f"{distribution}; set Distribution to normal or clear {header}")
        elif not MIN_CAPABILITY <= value <= MAX_CAPABILITY:
            ctx.add(cell(header.lower()).ref, f"{header} must be at least {MIN_CAPABILITY:g} "
                    f"and at most {MAX_CAPABILITY:g}, got {value:g}")
    if fields.get("shift_direction") is not None and (cp is None or cpk is None or cpk >= cp):
        ctx.note(cell("shift_direction").ref, "the Shift has no effect here: a mean shift needs a "
                 "Cpk below the Cp (or a numeric offset)")
    if cp is not None and cpk is not None and cpk > cp:
        ctx.add(cell("cpk").ref, f"Cpk {cpk:g} is above Cp {cp:g}; Cpk = Cp for a centred process "
                "and smaller when the mean is shifted")
    lower, upper = fields.get("lower"), fields.get("upper")
    if distribution == "rayleigh" and lower is not None and lower < 0:
        ctx.add(cell("lower").ref, "a rayleigh (radial) error is never negative; set Lower to 0 "
                "or more")
    for name in ("lower", "upper", "nominal", "min_width", "envelope_lower", "envelope_upper"):
        value = fields.get(name)
        if value is not None and abs(value) > MAX_LENGTH_MM:
            ctx.add(cell(name).ref, f"{value / scale:g} {unit} is beyond any dimension a stack "
                    f"holds (more than {MAX_LENGTH_MM / 1000:g} m); check the value and its unit")
    if lower is not None and upper is not None and 0 < upper - lower < MIN_WIDTH_MM:
        ctx.add(cell("upper").ref, f"the band is {(upper - lower) / scale:.3g} {unit} wide, below "
                f"{MIN_WIDTH_MM:g} mm, the smallest width tolalloc computes with; give it zero width "
                "(Lower = Upper) or a real band")
    sensitivity = fields.get("sensitivity")
    if sensitivity is not None and abs(sensitivity) > MAX_SENSITIVITY:
        ctx.add(cell("sensitivity").ref, f"the sensitivity {sensitivity:g} is beyond "
                f"{MAX_SENSITIVITY:g}; check the value and its unit")
    env_lo, env_hi = fields.get("envelope_lower"), fields.get("envelope_upper")
    if env_lo is not None and env_hi is not None and env_lo >= env_hi:
        ctx.add(cell("envelope_lower").ref, f"Envelope lower {env_lo / scale:g} must be below "
                f"Envelope upper {env_hi / scale:g}")
    min_width = fields.get("min_width")
    if min_width is not None and min_width < 0:
        ctx.add(cell("min_width").ref, f"Min width must be 0 or more {unit}")
    room_lo = env_lo if env_lo is not None else lower
    room_hi = env_hi if env_hi is not None else upper
    if (min_width is not None and room_lo is not None and room_hi is not None
            and min_width > room_hi - room_lo + 1e-12 * scale):
        where = ("the envelope" if env_lo is not None or env_hi is not None
                 else "the current band (without an envelope a band may only tighten)")
        ctx.add(cell("min_width").ref, f"Min width {min_width / scale:g} {unit} is wider than "
                f"{where}, {(room_hi - room_lo) / scale:g} {unit}; widen the envelope or lower the "
                "min width")
    for header, key, low, high, strict in (("Cost A", "cost_a", -MAX_COST, MAX_COST, False),
                                           ("Cost B", "cost_b", 0, MAX_COST, False),
                                           ("Cost k", "cost_k", 0, MAX_COST_EXPONENT, True),
                                           ("Cost tau", "cost_tau", 0, MAX_LENGTH_MM, True)):
        value = fields.get(key)
        if value is None:
            continue
        if (value <= low if strict else value < low) or value > high:
            ctx.add(cell(key).ref, f"{header} must be {'above' if strict else 'at least'} {low:g} "
                    f"and at most {high:g}, got {value:g}")
    if fields.get("cost_model") == "exponential" and fields.get("cost_tau") is None:
        ctx.add(cell("cost_tau").ref, f"the exponential cost model needs Cost tau (the width scale "
                f"in {unit}); fill it in or use reciprocal-power")


#: magnitudes beyond which a value is refused as a typo (a stack never holds them), chosen so
#: that every intermediate of the statistics and the solvers stays finite
MAX_LENGTH_MM = 1e6

MIN_WIDTH_MM = 1e-9

MAX_SENSITIVITY = 1e9

MAX_CAPABILITY = 100.0

#: a Cp of 0.001 is a sigma 167 times the band; below it (1e-300) the sigma overflows
MIN_CAPABILITY = 1e-3

def _spread_in_brackets(cell, ctx: ReadContext) -> bool:
    """True (a problem noted) for a law with a number in its trailing bracket ('normal (±4σ)',
    'Normal (Cp 1.33)'): a bracket is a note left out of a choice (schema.normalise), and
    this one would take the spread it gives with it (the band read as ±3 sigma, silently)."""
    if not isinstance(cell.value, str):
        return False
    law, bracket = split_bracket(cell.value)
    if bracket is None or not any(ch.isdigit() for ch in bracket):
        return False
    ctx.add(cell.ref, f"{cell.value.strip()!r}: the bracket '{bracket}' gives a spread, which "
            f"the {law or 'law'} alone does not carry; write the law alone and its spread in "
            "the Cp column (a band of ±k sigma is Cp = k/3; blank: ±3 sigma)")
    return True

MAX_COST = 1e12

MAX_COST_EXPONENT = 20.0

#: identical parts one row may stand for (each becomes a row of the stack)
MAX_QUANTITY = 1000
