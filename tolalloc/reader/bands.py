"""A row's band from every band source it fills in (Lower/Upper, Tol -/Tol +, a Tolerance
text or class, a Fit, Min/Max limits, a class written with the Nominal, the Settings'
general tolerance), each read in its unit or as a percentage of the nominal and checked
against the others: :class:`BandReader`, which :class:`~tolalloc.reader.rows.RowReader`
extends to the rest of the row."""
from __future__ import annotations

import math

from .. import fits, gdt
from ..iotools import Cell
from ..layout import Table
from ..schema import ROW_TYPES, row_type
from ..units import LENGTH_UNITS, length_unit
from ..values import NotANumber, Tolerance, of_nominal, parse_tolerance
from .cells import ReadContext, bad_value, describe, formula_problem, read_number

#: a band column's unit when it holds percentages of the nominal ('Tol (%)')
PERCENT = "%"


class BandReader:
    """The cells of a table's rows read as lengths, deviations and bands, every problem
    noted with its cell."""

    def __init__(self, table: Table, sheet_unit: str, header_units: dict, magnitudes: bool,
                 ctx: ReadContext):
        self.table, self.sheet_unit = table, sheet_unit
        self.header_units, self.magnitudes, self.ctx = header_units, magnitudes, ctx
        #: field -> refs of the cells formatted as percentages (warned once per column)
        self.percent_cells: dict[str, list[str]] = {}
        #: the Min/Max cells of rows whose limits sit near 0, far from a nominal (deviations?)
        self.limits_near_zero: list[str] = []
        #: row -> (its GD&T spec, the feature's size limits, the cell) for the row's law
        self.frames: dict[int, tuple[gdt.GdtSpec, tuple | None, str]] = {}

    def cell(self, row: int, name: str) -> Cell:
        column = self.table.columns.get(name)
        if column is None:
            first = self.table.columns.get("id") or next(iter(self.table.columns.values()))
            return Cell(self.table.sheet.title, row, first.index)
        return self.table.sheet.cell(row, column.index)

    def length(self, row: int, name: str, unit: str, expected: str):
        """A length in mm from a column, or None (blank, a problem, or a column whose header
        unit is unknown)."""
        cell = self.cell(row, name)
        if cell.empty or unit is None:
            return None
        if cell.percent:
            self.ctx.add(cell.ref, f"{describe(cell.value)} is formatted as a percentage (it "
                         f"shows {cell.value * 100:g}%); expected {expected} in {unit}: format the "
                         "cell as a number")
            return None
        found = read_number(cell, self.ctx, f"{expected} in {unit}", unit_ok=True)
        if found is None:
            return None
        number, written = found
        if written is not None:
            given = length_unit(written)
            if given is None:
                self.ctx.add(cell.ref, f"{describe(cell.value)}: '{written}' is not a length "
                             "unit (mm, um, in, mil)")
                return None
            unit = given
        return number * LENGTH_UNITS[unit]

    def deviation(self, row: int, name: str, unit: str, expected: str, nominal, nominal_unit: str):
        """A band deviation in mm: a length (:meth:`length`), or a percentage of the row's
        nominal (a header in %, a cell formatted as a percentage, a number typed with %)."""
        cell = self.cell(row, name)
        if cell.empty or unit is None:
            return None
        typed = isinstance(cell.value, str) and cell.value.strip().endswith("%")
        if not (cell.percent or unit == PERCENT or typed):
            return self.length(row, name, unit, expected)
        found = read_number(cell, self.ctx, f"{expected} in %", unit_ok=True)
        if found is None:
            return None
        number, written = found
        if written not in (None, PERCENT):
            self.ctx.add(cell.ref, f"{describe(cell.value)}: the column is in %, so it cannot "
                         f"carry the unit {written}; write the percentage alone")
            return None
        if cell.percent and written is None:
            fraction = number
            how = f"the cell is formatted as a percentage and shows {number * 100:g}%"
            self.percent_cells.setdefault(name, []).append(cell.ref)
        else:
            fraction = number / 100.0
            how = ("typed with %" if written else
                   f"the header '{self.table.columns[name].label}' is in %")
        found = self.of_nominal(cell, (fraction,), nominal, nominal_unit, how)
        return None if found is None else found[0]

    def of_nominal(self, cell: Cell, fractions: tuple[float, ...], nominal, nominal_unit: str,
                   how: str) -> list[float] | None:
        """Deviations in mm given as ``fractions`` of the row's nominal, said in the notes;
        None (a problem noted) when the row has no nominal to take them of."""
        if not nominal:
            self.ctx.add(cell.ref, f"{describe(cell.value)} is a percentage of the nominal "
                         f"({how}), but the row's Nominal is {'0' if nominal == 0 else 'empty'}; "
                         "give the Nominal or write the deviation in a length unit")
            return None
        values = [of_nominal(f, nominal) for f in fractions]
        scale = LENGTH_UNITS[nominal_unit]
        if len(fractions) == 2 and fractions[0] == -fractions[1]:
            shown = f"±{fractions[1] * 100:g}%", f"±{values[1] / scale:g} {nominal_unit}"
        elif len(fractions) == 2:
            shown = (f"{fractions[0] * 100:+g}% / {fractions[1] * 100:+g}%",
                     f"[{values[0] / scale:g}, {values[1] / scale:g}] {nominal_unit}")
        else:
            shown = f"{fractions[0] * 100:g}%", f"{values[0] / scale:g} {nominal_unit}"
        self.ctx.note(cell.ref, f"{describe(cell.value)} read as {shown[0]} of the nominal "
                      f"{nominal / scale:g} {nominal_unit}: {shown[1]} ({how})")
        return values

    def nominal_class(self, r: int) -> tuple[Cell, fits.FitBand | None] | None:
        """The Nominal cell when it holds a size with its tolerance class (``Ø20 H7``): the
        cell and the class (None: a problem noted); None when it holds no class."""
        if "nominal" not in self.table.columns:
            return None
        cell = self.cell(r, "nominal")
        if not isinstance(cell.value, str) or cell.formula is not None:
            return None
        try:
            fit = fits.parse_fit(cell.value, self.ctx.convention)
        except fits.NotAFit as error:
            self.ctx.add(cell.ref, f"{describe(cell.value)}: {error}")
            return cell, None
        if fit is None:
            return None
        if fit.size is None:
            self.ctx.add(cell.ref, f"{describe(cell.value)} is a tolerance class without a "
                         f"size; write the size with it (Ø25 {fit.letter}{fit.grade}) or the "
                         "size here and the class in a Tolerance or Fit column")
            return cell, None
        return cell, fit

    def class_band(self, cell: Cell, nominal, nominal_unit: str):
        """The band of the ISO 286 tolerance class (``H7``, ``25 g6``) or the ISO 2768-1
        class (``ISO 2768-m``) written in ``cell``: (lower, upper, what, nominal) in mm, said
        in the notes; None when the cell names no class, False when it does and a problem is
        noted."""
        ctx, text = self.ctx, cell.text
        general = fits.parse_general_class(text)
        try:
            fit = fits.parse_fit(text, ctx.convention) if general is None else None
        except fits.NotAFit as error:
            ctx.add(cell.ref, f"{describe(cell.value)}: {error}")
            return False
        if fit is None and general is None:
            return None
        if fit is not None and fit.size is not None:
            if nominal is not None and not math.isclose(abs(nominal), fit.size, rel_tol=1e-9):
                ctx.add(cell.ref, f"the class {fit.label} gives the size {fit.size:g} mm but the "
                        f"Nominal says {nominal / LENGTH_UNITS[nominal_unit]:g} {nominal_unit}; "
                        "make them agree")
                return False
            nominal = fit.size if nominal is None else nominal
        if not nominal:
            example = f"Ø25 {fit.letter}{fit.grade}" if fit is not None else "a Nominal"
            ctx.add(cell.ref, f"{describe(cell.value)} needs the size it applies at, but the "
                    f"row's Nominal is {'0' if nominal == 0 else 'empty'}; give the Nominal or "
                    f"write the size with the class ({example})")
            return False
        if fit is None:
            return self.general_band(cell, general, nominal)
        size = abs(nominal)
        try:
            lower, upper = fit.band(size)
        except fits.NotAFit as error:
            ctx.add(cell.ref, f"{describe(cell.value)}: {error}")
            return False
        label = fit.label if fit.size is not None else f"{size:g} {fit.letter}{fit.grade}"
        ctx.note(cell.ref, f"{label} -> {fits.shown(lower, upper)} mm (ISO 286-1:2010, the "
                 f"{'hole' if fit.letter.isupper() else 'shaft'} {fit.letter}{fit.grade} at "
                 f"{size:g} mm)")
        return lower, upper, f"ISO 286 deviations of {label}", nominal

    def general_band(self, cell: Cell, general: str, nominal, settings: bool = False):
        """± the ISO 2768-1 deviation of class ``general`` at the row's nominal [mm]: (lower,
        upper, what, nominal), said in the notes (in the warnings when it comes from the
        Settings' general_tolerance: the row gave no band); False when a problem is noted."""
        size = abs(nominal)
        try:
            half = fits.general_tolerance(general, size)
        except ValueError as error:
            self.ctx.add(cell.ref, f"{describe(cell.value)}: {error}")
            return False
        said = (f"ISO 2768-{general} ({fits.GENERAL_NAMES[general]}) at {size:g} mm -> "
                f"{fits.shown(-half, half)} mm (ISO 2768-1:1989 Table 1, "
                f"{fits.general_range(size)})")
        if settings:
            self.ctx.warnings.append(f"{cell.ref}: the row gives no band; the general tolerance "
                                     f"{self.ctx.general[1]!r} ({self.ctx.general[2]}) applies: "
                                     + said)
        else:
            self.ctx.note(cell.ref, said)
        return -half, half, f"ISO 2768-{general} deviations", nominal

    def band(self, r: int, name: str, nominal, unit_of, shown_unit, nominal_class=None):
        """(lower, upper, nominal, the band as written): deviations in mm from the first
        complete band source, every other source given checked against it; None when there
        is none. A source read is (lower, upper, what, cells); a tolerance class or a
        tolerance text with a size gives the nominal the later sources see."""
        ctx, columns = self.ctx, self.table.columns
        if any(unit is None for unit in self.header_units.values()):
            return None  # a band column's header unit is unknown: said once, at the header
        start = len(ctx.problems)
        nominal_unit = unit_of("nominal") if "nominal" in columns else self.sheet_unit
        found = []
        if nominal_class is not None and nominal_class[1] is not None:
            found.append(self.from_nominal_class(nominal_class, nominal_unit))
        if "lower" in columns or "upper" in columns:
            found.append(self.from_lower_upper(r, nominal, nominal_unit, unit_of))
        if "tol_minus" in columns or "tol_plus" in columns:
            found.append(self.from_tol_minus_plus(r, nominal, nominal_unit, unit_of))
        geometric = self.from_geometric(r, name, unit_of) \
            if columns.keys() & {"tolerance", "row_type", "feature_size"} else None
        if geometric is False:
            return None
        if geometric:
            found.append(geometric)
        elif "tolerance" in columns:
            read = self.from_tolerance(r, nominal, nominal_unit, unit_of)
            if read is None:
                return None
            source, nominal = read
            found.append(source)
        if "fit" in columns:
            source, nominal = self.from_fit(r, nominal, nominal_unit)
            found.append(source)
        if "min_limit" in columns or "max_limit" in columns:
            found.append(self.from_limits(r, nominal, unit_of))
        found = [source for source in found if source is not None]
        if not found and ctx.general is not None and len(ctx.problems) == start:
            source = self.from_general_tolerance(r, name, nominal)
            found = [source] if source is not None else []
        if not found:
            if len(ctx.problems) == start and not (nominal_class and nominal_class[1] is None):
                self.no_band(r, name)
            return None
        return self.agreed(r, found, nominal, shown_unit)

    def from_nominal_class(self, nominal_class: tuple[Cell, fits.FitBand], nominal_unit: str):
        """The band of the tolerance class written with the size in the Nominal cell
        (``Ø20 H7``), or None."""
        cell, fit = nominal_class
        read = self.class_band(cell, None, "mm")
        if not read:
            return None
        if nominal_unit != "mm":
            self.ctx.warnings.append(f"{cell.ref}: the size of {fit.label} is read in mm (ISO 286 "
                                     f"sizes are), not in the column's {nominal_unit}")
        return read[0], read[1], read[2], cell.ref

    def from_lower_upper(self, r: int, nominal, nominal_unit: str, unit_of):
        """The band of the Lower and Upper cells, or None (both blank, or a problem noted)."""
        ctx = self.ctx
        lower_cell, upper_cell = self.cell(r, "lower"), self.cell(r, "upper")
        if lower_cell.empty and upper_cell.empty:
            return None
        lower = self.deviation(r, "lower", unit_of("lower"), "lower end of the deviation "
                               "band", nominal, nominal_unit)
        upper = self.deviation(r, "upper", unit_of("upper"), "upper end of the deviation "
                               "band", nominal, nominal_unit)
        for c, what in ((lower_cell, "Lower"), (upper_cell, "Upper")):
            if c.empty:
                ctx.add(c.ref, f"{what} is empty; expected the {what.lower()} end of the "
                        f"deviation band in {unit_of(what.lower())}")
        if lower is None or upper is None:
            return None
        return lower, upper, "Lower/Upper", f"{lower_cell.ref}:{upper_cell.coordinate}"

    def from_tol_minus_plus(self, r: int, nominal, nominal_unit: str, unit_of):
        """The band of the Tol - and Tol + cells (a blank one is 0; amounts below nominal
        where the column has no minus signs), or None."""
        minus_cell, plus_cell = self.cell(r, "tol_minus"), self.cell(r, "tol_plus")
        if minus_cell.empty and plus_cell.empty:
            return None
        minus = self.deviation(r, "tol_minus", unit_of("tol_minus"), "the tolerance "
                               "below nominal", nominal, nominal_unit)
        plus = self.deviation(r, "tol_plus", unit_of("tol_plus"), "the tolerance above "
                              "nominal", nominal, nominal_unit)
        if minus_cell.empty:
            minus = 0.0
        if plus_cell.empty:
            plus = 0.0
        if minus is None or plus is None:
            return None
        if self.magnitudes:
            minus = -abs(minus)
        return minus, plus, "Tol -/Tol +", f"{minus_cell.ref}:{plus_cell.coordinate}"

    def from_geometric(self, r: int, name: str, unit_of):
        """The band of a GD&T row (a Type column, or a frame in the Tolerance cell:
        tolalloc.gdt, docs/model.md section 12): (lower, upper, what, where) in mm; None for
        a plain row, False when a problem is noted. Its spec waits in :attr:`frames` for the
        row's law (RowReader.frame_law)."""
        ctx, columns = self.ctx, self.table.columns
        kind = characteristic = None
        type_cell = self.cell(r, "row_type")
        if "row_type" in columns and not type_cell.empty and not formula_problem(type_cell, ctx):
            found = row_type(type_cell.text)
            if found is None:
                ctx.add(type_cell.ref, f"{describe(type_cell.value)} is not a row type; expected "
                        f"{', '.join(ROW_TYPES)} or a characteristic (flatness, TIR, ...)")
                return False
            kind, characteristic = found
        cell = self.cell(r, "tolerance")
        text = None
        if "tolerance" in columns and not cell.empty and cell.formula is None:
            text = repr(float(cell.value)) if isinstance(cell.value, (int, float)) else cell.text
        size_cell = self.cell(r, "feature_size")
        sized = "feature_size" in columns and not size_cell.empty
        scale = LENGTH_UNITS.get(unit_of("tolerance"), 1.0)  # a % header: refused below
        if kind in (None, "band"):
            try:
                spec = None if text is None else gdt.parse_gdt(text, ctx.convention,
                                                               unit_scale=scale)
            except gdt.NotGdt as error:
                ctx.add(cell.ref, f"{describe(cell.value)}: {error}")
                return False
            if spec is None:
                if sized:
                    ctx.note(size_cell.ref, f"the Feature size of '{name}' is not used: it gives "
                             "the bonus of a position at MMC or LMC, and the row has none")
                return None
            if kind == "band":
                ctx.add(type_cell.ref, f"the Type says band but the Tolerance "
                        f"{describe(cell.value)} is a geometric tolerance ({spec.characteristic})"
                        f"; write the Type {spec.kind} or clear it")
                return False
        else:
            if text is None:
                where = cell if "tolerance" in columns else type_cell
                ctx.add(where.ref, f"'{name}' is a {characteristic or kind} row: give its "
                        "geometric tolerance in a Tolerance column (⌖ Ø0.05 Ⓜ A B, or Ø0.05 MMC "
                        "A B with the Type)")
                return False
            try:
                spec = gdt.parse_gdt(text, ctx.convention, kind=kind,
                                     characteristic=characteristic or None, unit_scale=scale)
            except gdt.NotGdt as error:
                ctx.add(cell.ref, f"{describe(cell.value)}: {error}")
                return False
        if unit_of("tolerance") not in LENGTH_UNITS:
            ctx.add(cell.ref, f"{spec.label} is a length, but the header "
                    f"'{columns['tolerance'].label}' is in {unit_of('tolerance')}; write the "
                    "geometric tolerance in a length column")
            return False
        limits = None
        if sized and not formula_problem(size_cell, ctx):
            if spec.kind != "position" or spec.modifier == "RFS":
                ctx.note(size_cell.ref, f"the Feature size of '{name}' is not used: {spec.label} "
                         "has no bonus (only a position at MMC or LMC has)")
            else:
                try:
                    limits = gdt.parse_feature_size(size_cell.text, ctx.convention,
                                                    LENGTH_UNITS[unit_of("nominal")])
                except gdt.NotGdt as error:
                    ctx.add(size_cell.ref, str(error))
                    return False
        try:
            band = gdt.equivalent(spec, None if limits is None else limits[:2])
        except gdt.NotGdt as error:
            ctx.add(cell.ref, f"{describe(cell.value)}: {error}")
            return False
        self.frames[r] = (spec, limits, cell.ref)
        return band.lower, band.upper, f"GD&T {spec.label}", cell.ref

    def from_tolerance(self, r: int, nominal, nominal_unit: str, unit_of):
        """The Tolerance cell: a tolerance class (H7, 25 g6, ISO 2768-m) or a tolerance text
        (:meth:`from_tolerance_text`); (the band or None, the nominal)."""
        cell = self.cell(r, "tolerance")
        if isinstance(cell.value, str) and cell.formula is None:
            read = self.class_band(cell, nominal, nominal_unit)
            if read:
                return (read[0], read[1], read[2], cell.ref), read[3]
            if read is False:
                return None, nominal
        return self.from_tolerance_text(cell, nominal, nominal_unit, unit_of)

    def from_tolerance_text(self, cell: Cell, nominal, nominal_unit: str, unit_of):
        """A tolerance as typed (±0.02, +0.1/-0.05, 20 ±0.1, ±0.5%): (the band or None, the
        nominal, the text's own where it gives one); None when its unit or its nominal
        cannot be taken (a problem noted): then the row has no band."""
        ctx, columns = self.ctx, self.table.columns
        if cell.empty or formula_problem(cell, ctx) or bad_value(
                cell, ctx, "a tolerance such as ±0.02"):
            return None, nominal
        if isinstance(cell.value, (int, float)):
            text = repr(float(cell.value))
        else:
            text = str(cell.value)
        try:
            tolerance = parse_tolerance(text, ctx.convention)
        except NotANumber as error:
            ctx.add(cell.ref, f"{describe(cell.value)} is {str(error)}")
            return None, nominal
        unit = unit_of("tolerance")
        tolerance, how = self.percent_tolerance(cell, tolerance, unit)
        if tolerance.unit is not None:
            unit = length_unit(tolerance.unit)
            if unit is None:
                ctx.add(cell.ref, f"'{tolerance.unit}' is not a length unit (mm, um, in, mil)")
                return None
        if tolerance.note and not tolerance.relative:
            ctx.note(cell.ref, tolerance.note)
        if tolerance.nominal is not None:
            text_unit = nominal_unit if "nominal" in columns or unit == PERCENT \
                or tolerance.relative else unit
            text_nominal = tolerance.nominal * LENGTH_UNITS[text_unit]
            if nominal is not None and not math.isclose(nominal, text_nominal,
                                                        rel_tol=1e-9, abs_tol=1e-12):
                ctx.add(cell.ref, f"the tolerance text gives the nominal "
                        f"{tolerance.nominal:g} but the Nominal column says "
                        f"{nominal / LENGTH_UNITS[unit_of('nominal')]:g}; make them agree")
                return None
            nominal = text_nominal
        if tolerance.relative:
            band = self.of_nominal(cell, (tolerance.lower, tolerance.upper), nominal,
                                   nominal_unit, how)
            return (None if band is None else (*band, "Tolerance", cell.ref)), nominal
        scale = LENGTH_UNITS[unit]
        return (tolerance.lower * scale, tolerance.upper * scale, "Tolerance", cell.ref), nominal

    def percent_tolerance(self, cell: Cell, tolerance: Tolerance, unit: str
                          ) -> tuple[Tolerance, str]:
        """The tolerance as a fraction of the nominal where the cell is formatted as a
        percentage or the header is in %, and how that is known (for the notes)."""
        if isinstance(cell.value, (int, float)) and cell.percent:
            size = abs(float(cell.value))
            self.percent_cells.setdefault("tolerance", []).append(cell.ref)
            return (Tolerance(-size, size, relative=True),
                    f"the cell is formatted as a percentage and shows ±{size * 100:g}%")
        if unit == PERCENT and not tolerance.relative and tolerance.unit is None:
            return (Tolerance(tolerance.lower / 100.0, tolerance.upper / 100.0, tolerance.nominal,
                              relative=True),
                    f"the header '{self.table.columns['tolerance'].label}' is in %")
        return tolerance, "typed with %"

    def from_fit(self, r: int, nominal, nominal_unit: str):
        """The Fit cell's tolerance class: (the band or None, the nominal it gives)."""
        ctx, cell = self.ctx, self.cell(r, "fit")
        if cell.empty or formula_problem(cell, ctx) or bad_value(
                cell, ctx, "a tolerance class such as H7, g6 or ISO 2768-m"):
            return None, nominal
        read = self.class_band(cell, nominal, nominal_unit) if isinstance(cell.value, str) else None
        if read:
            return (read[0], read[1], read[2], cell.ref), read[3]
        if read is None:
            ctx.add(cell.ref, f"{describe(cell.value)} is not a tolerance class; write an "
                    "ISO 286 class (H7, g6, 25 js7) or an ISO 2768-1 class (ISO 2768-m)")
        return None, nominal

    def from_limits(self, r: int, nominal, unit_of):
        """The band of the Min and Max limits (sizes, taken off the nominal), or None."""
        ctx = self.ctx
        low_cell, high_cell = self.cell(r, "min_limit"), self.cell(r, "max_limit")
        if low_cell.empty and high_cell.empty:
            return None
        low = self.length(r, "min_limit", unit_of("min_limit"), "the smallest acceptable size")
        high = self.length(r, "max_limit", unit_of("max_limit"), "the largest acceptable size")
        for c, what in ((low_cell, "the smallest"), (high_cell, "the largest")):
            if c.empty:
                ctx.add(c.ref, f"the limit is empty; expected {what} acceptable size")
        if low is None or high is None:
            return None
        base = nominal if nominal is not None else 0.0
        if base and max(abs(low), abs(high)) < 0.5 * abs(base):  # _looks_like_limits reversed
            self.limits_near_zero.append(f"{low_cell.coordinate}:{high_cell.coordinate}")
        return low - base, high - base, "Min/Max limits", f"{low_cell.ref}:{high_cell.coordinate}"

    def from_general_tolerance(self, r: int, name: str, nominal):
        """The band of the Settings' general_tolerance for a row that gives none, or None (a
        problem noted when the row has no nominal to take it at)."""
        ctx, cell = self.ctx, self.cell(r, "nominal")
        if not nominal:
            ctx.add(cell.ref, f"'{name}' has no band, and the general tolerance "
                    f"{ctx.general[1]!r} ({ctx.general[2]}) needs its Nominal; give the "
                    "Nominal or the band")
            return None
        read = self.general_band(cell, ctx.general[0], nominal, settings=True)
        return (read[0], read[1], read[2], cell.ref) if read else None

    def no_band(self, r: int, name: str) -> None:
        """The problem of a row with values but no band."""
        ctx, columns = self.ctx, self.table.columns
        if "lower" in columns and "upper" in columns:
            where = f"{self.cell(r, 'lower').ref}:{self.cell(r, 'upper').coordinate}"
            ctx.add(where, f"'{name}' has no band: Lower and Upper are empty; fill in the "
                    "deviation band or delete the row")
            return
        first = next(columns[n] for n in ("lower", "tol_minus", "tolerance", "min_limit",
                                          "upper", "tol_plus", "max_limit", "fit")
                     if n in columns)
        ctx.add(f"{self.table.sheet.title}!{first.letter}{r}", f"'{name}' has no band: "
                "its band columns are empty; fill in the band or delete the row")

    def agreed(self, r: int, found: list, nominal, shown_unit: str):
        """The first band source's band when every other agrees with it and it runs forwards:
        (lower, upper, nominal, the band as written); None with a problem noted otherwise."""
        ctx = self.ctx
        lower, upper, what, where = found[0]
        scale = LENGTH_UNITS[shown_unit]
        for other_lower, other_upper, other, other_where in found[1:]:
            if not (math.isclose(lower, other_lower, rel_tol=1e-6, abs_tol=1e-9)
                    and math.isclose(upper, other_upper, rel_tol=1e-6, abs_tol=1e-9)):
                ctx.add(other_where, f"the {other} give the band [{other_lower / scale:g}, "
                        f"{other_upper / scale:g}] {shown_unit} but the {what} at {where} give "
                        f"[{lower / scale:g}, {upper / scale:g}]; correct one of them")
                return None
        if lower > upper:
            ctx.add(where, f"Lower {lower / scale:g} is above Upper {upper / scale:g}; the band is "
                    "[Lower, Upper]: swap the two values" if what == "Lower/Upper" else
                    f"the band [{lower / scale:g}, {upper / scale:g}] from {what} runs backwards; "
                    "correct the values")
            return None
        return lower + 0.0, upper + 0.0, nominal, self.written(r, what, where)

    #: the columns a band source of :meth:`band` is read from
    BAND_SOURCES = {"Lower/Upper": ("lower", "upper"), "Tol -/Tol +": ("tol_minus", "tol_plus"),
                    "Tolerance": ("tolerance",), "Min/Max limits": ("min_limit", "max_limit")}

    def written(self, r: int, what: str, where: str) -> str:
        """The band as the sheet writes it: its cells' text and where (a tolerance class
        read from a Nominal or Fit cell by its label)."""
        fields = self.BAND_SOURCES.get(what)
        if fields is None:
            return f"{what} ({where})"
        texts = " / ".join(self.cell(r, f).text or "(blank)" for f in fields)
        return f"{what} {texts} ({where})"
