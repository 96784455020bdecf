"""The workbook schema: the one source of sheet names, headers, keys, choices and units.

The reader, the template generator and the writer all take their names from here, so a
hand-made workbook with these sheets and headers works as well as a generated template.
Header and key matching ignores case, surrounding spaces, a trailing unit in brackets and
the difference between spaces, hyphens and underscores (``Min width`` = ``min_width``).
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from .distributions import DISTRIBUTIONS

SETTINGS_SHEET = "Settings"
CONTRIBUTORS_SHEET = "Contributors"
INSTRUCTIONS_SHEET = "Instructions"
PROFILE_TARGET_SHEET = "Profile target"
#: result sheets of the rare-event yield (tolalloc.rare) and the Sobol indices
#: (tolalloc.sensitivity) in a results workbook (tolalloc.writer.rare_sheets)
RARE_YIELD_SHEET = "Rare yield"
SOBOL_SHEET = "Sobol"
#: output N's own result sheets in the results workbook of several outputs (N its row on the
#: Outputs sheet, from 1): ``Output 1 Summary``, ``Output 1 Yield``, ... (tolalloc.writer)
OUTPUT_SHEET = "Output {number} {sheet}"
#: a verdict's yield_method in words (the Summary's verdict Yield note, read back by
#: tolalloc.htmlreport.readback)
YIELD_METHOD_WORDS = {"monte-carlo": "Monte Carlo",
                      "staggered monte-carlo": "staggered Monte Carlo",
                      "exact": "exact convolution"}
#: correlated rows (tolalloc.correlation): one pair a row, ID, ID, rho
CORRELATION_SHEET = "Correlation"
CORRELATION_HEADERS = ("ID", "ID", "Rho")
#: header spellings of the Correlation sheet's rho column (normalised)
RHO_KEYS = ("rho", "ρ", "correlation", "r", "correlation_coefficient")
#: the Contributors column of the rows' lot / setup groups
GROUP_HEADER = "Correlation group"
#: several outputs of one set of rows (tolalloc.outputs): one output a row of this sheet,
#: each with a ``Sensitivity[NAME]`` column on the Contributors sheet (linear stacks)
OUTPUTS_SHEET = "Outputs"
OUTPUTS_HEADERS = ("Name", "Lower limit", "Upper limit", "Yield target", "Unit")
#: the Outputs column of a formula model's outputs: each output's formula over the contributor
#: IDs (as output_formula), the cell that holds it (as output_cell), or a formula typed in it
OUTPUT_FORMULA_HEADER = "Formula"
#: the Outputs column of an rv-reducer model's outputs: which stage of the reducer each output
#: is (RV_STAGES, a number as the Contributors' Stage is written) or its whole lost motion
#: (OUTPUT_STAGE_TOTAL); its other spellings (normalised) in OUTPUT_STAGE_ALIASES
OUTPUT_STAGE_HEADER = "Stage"
OUTPUT_STAGE_ALIASES = ("stage_no", "stage_number", "rv_stage")
OUTPUT_STAGE_TOTAL = "total"
#: the Contributors header of output NAME's sensitivities
OUTPUT_SENSITIVITY_HEADER = "Sensitivity[{name}]"
_OUTPUT_SENSITIVITY = re.compile(r"\s*sensitivity\s*\[\s*(.*?)\s*\]\s*$", re.IGNORECASE | re.DOTALL)


def output_sensitivity_name(header: object, names) -> str | None:
    """The output of ``names`` (the Outputs sheet's, as written) whose sensitivities the
    header ``Sensitivity[NAME]`` holds, or None. Matched against the names, case and
    surrounding spaces ignored, because ``Sensitivity [mm/mm]`` is a unit in brackets: only
    a bracket that names an output makes the column that output's."""
    found = _OUTPUT_SENSITIVITY.match(str(header))
    if found is None:
        return None
    wanted = found.group(1).casefold()
    return next((name for name in names if name.strip().casefold() == wanted), None)

#: the Contributors column of a row's type: a plain band, or a geometric tolerance the
#: reader turns into its equivalent contributor (tolalloc.gdt, docs/model.md "GD&T rows")
TYPE_HEADER = "Type"
TYPE_ALIASES = ("row type", "tolerance type", "type of tolerance", "characteristic type")
ROW_TYPES = ("band", "position", "runout", "profile", "form", "orientation", "float")
#: Type spellings of a plain band
BAND_SPELLINGS = ("band", "size", "dimension", "linear", "plain", "±")
#: the Contributors column of a feature's size limits (the bonus of a position at MMC / LMC)
FEATURE_SIZE_HEADER = "Feature size"
FEATURE_SIZE_ALIASES = ("feature size limits", "size limits", "size of feature",
                        "limits of size")
#: the geometric characteristics a row may state, -> (its row type, its symbols and words in
#: lower case) (ASME Y14.5-2018 / ISO 1101:2017 symbols); tolalloc.gdt
#: reads a feature control frame's text with them, and a Type cell may name one
GDT_CHARACTERISTICS = {
    "position": ("position", ("⌖", "position", "true position", "tp", "pos")),
    "circular runout": ("runout", ("↗", "circular runout", "runout", "run-out", "circular run-out",
                                   "radial runout", "radial run-out", "tir", "fim", "fir")),
    "total runout": ("runout", ("⌰", "total runout", "total run-out")),
    "profile of a surface": ("profile", ("⌓", "profile of a surface", "surface profile",
                                         "profile")),
    "profile of a line": ("profile", ("⌒", "profile of a line", "line profile")),
    "flatness": ("form", ("⏥", "flatness", "flat")),
    "straightness": ("form", ("⏤", "straightness")),
    "circularity": ("form", ("○", "circularity", "roundness")),
    "cylindricity": ("form", ("⌭", "cylindricity")),
    "parallelism": ("orientation", ("∥", "//", "parallelism")),
    "perpendicularity": ("orientation", ("⟂", "⊥", "perpendicularity", "squareness")),
    "angularity": ("orientation", ("∠", "angularity")),
    "float": ("float", ("float", "pin float", "fastener float")),
    "datum shift": ("float", ("datum shift", "datum float")),
}


def row_type(value: object) -> tuple[str, str] | None:
    """A Type cell -> (row type, characteristic): ``'position'`` -> ('position',
    'position'), ``'Flatness'`` -> ('form', 'flatness'), ``'TIR'`` -> ('runout', 'circular
    runout'), blank or a band spelling -> ('band', ''); None when not recognised."""
    text = " ".join(str(value or "").strip().lower().replace("_", " ").replace("-", " ").split())
    if text in ("",) + BAND_SPELLINGS:
        return "band", ""
    for name, (kind, words) in GDT_CHARACTERISTICS.items():
        if text in {w.replace("-", " ") for w in words}:
            return kind, name
    if text in ROW_TYPES:
        return text, ""
    return None


MODELS = ("rv-reducer", "linear", "formula")
METHODS = ("none", "least-cost", "min-change", "proportional", "equal-effect", "centering")
CRITERIA = ("worst-case", "statistical")
YIELD_METHODS = ("monte-carlo", "exact", "both")
COST_MODELS = ("reciprocal-power", "exponential")
RV_STAGES = ("1", "2", "3")


def rv_stage(text: object) -> str:
    """An RV Stage cell's text as RV_STAGES writes it: 2, 2.0, 'stage 2', 'Stage2' -> '2'
    (any other text lowered and stripped, for the caller to refuse)."""
    return str(text).lower().replace("stage", "").strip().removesuffix(".0")
YES_NO = ("yes", "no")
UNITS = ("mm", "um", "in", "mil")


def normalise(name: object) -> str:
    r"""Comparable form of a header or key: ``' Min-Width [mm] '`` -> ``'min_width'``.

    A trailing bracket (the text ends in ``]`` or ``)``) is cut from the first ``[`` or ``(``
    after the last line break, with the spaces before it: what ``re.sub(r"\s*[\[(].*?[\])]
    \s*$", "", text)`` does, in time linear in the text (that pattern took 50 s on one
    32,767-character cell of brackets)."""
    return _SEPARATORS.sub("_", split_bracket(str(name).lower())[0]).strip("_")


def split_bracket(text: str) -> tuple[str, str | None]:
    """(``text`` stripped without its trailing bracket, that bracket or None), as
    :func:`normalise` cuts it: ``'normal (±4σ)'`` -> ``('normal', '(±4σ)')``."""
    text = text.strip()
    if text.endswith(("]", ")")):
        opening = _OPENING.search(text, text.rfind("\n") + 1, len(text) - 1)
        if opening is not None:
            return text[:opening.start()].rstrip(), text[opening.start():]
    return text, None


_OPENING = re.compile(r"[\[(]")
_SEPARATORS = re.compile(r"[\s\-_]+")


#: the result columns tolalloc writes beside a contributors table (writer.py), in order (the
#: allocation ones only with an allocation); their headers carry a unit or a qualifier in
#: brackets. The reader knows them as its own in a results workbook: never read, replaced
#: by the next run.
OUTPUT_SENSITIVITY = "Computed sensitivity"
OUTPUT_SOURCE = "Sensitivity source"
OUTPUT_VARIANCE_SHARE = "Variance share"
OUTPUT_WORST_CASE_SHARE = "Worst-case share"
OUTPUT_ALLOCATED_LOWER = "Allocated lower"
OUTPUT_ALLOCATED_UPPER = "Allocated upper"
OUTPUT_AT_LIMIT = "At limit"
OUTPUT_COLUMNS = (OUTPUT_SENSITIVITY, OUTPUT_SOURCE, OUTPUT_VARIANCE_SHARE,
                  OUTPUT_WORST_CASE_SHARE, OUTPUT_ALLOCATED_LOWER, OUTPUT_ALLOCATED_UPPER,
                  OUTPUT_AT_LIMIT)
#: their headers as readers compare them (``normalise`` drops the bracketed qualifier)
OUTPUT_KEYS = frozenset(normalise(header) for header in OUTPUT_COLUMNS)


@dataclass(frozen=True)
class SettingSpec:
    """One ``Settings`` key.

    kind : 'choice' | 'number' | 'integer' | 'fraction' | 'yes-no' | 'text'
    unit : the unit of the value ('output unit': arcmin for rv-reducer, else output_unit)
    models : the models that accept the key
    required : the models for which the key must be given
    default : used when the key is absent or blank
    """

    key: str
    kind: str
    unit: str
    description: str
    models: tuple[str, ...] = MODELS
    default: object = None
    required: tuple[str, ...] = ()
    choices: tuple[str, ...] = ()
    group: str = "General"

    def unit_for(self, model: str, output_unit: str = "mm") -> str:
        """The unit of this key's value in ``model``."""
        if self.unit == "output unit":
            return "arcmin" if model == "rv-reducer" else output_unit
        return self.unit


RV = ("rv-reducer",)
LINEAR = ("linear",)
FORMULA = ("formula",)
#: the models whose output and limits are in the sheet's own unit
GENERAL = ("linear", "formula")

SETTINGS: tuple[SettingSpec, ...] = (
    SettingSpec("model", "choice", "", "Which model evaluates the stack", required=MODELS,
                choices=MODELS),
    SettingSpec("upper_limit", "number", "output unit",
                "Largest acceptable output (for rv-reducer: the backlash target)", default=1.0,
                required=GENERAL),
    SettingSpec("lower_limit", "number", "output unit",
                "Smallest acceptable output (for rv-reducer: below 0 the mesh binds)",
                default=0.0, required=GENERAL),
    SettingSpec("output_unit", "text", "", "Unit of the output and of the limits",
                models=GENERAL, default="mm"),
    SettingSpec("output_formula", "text", "", "formula model: the output as an Excel formula "
                "over the contributor IDs, e.g. =SQRT((A+B)^2+C^2)-D", models=FORMULA,
                group="Formula"),
    SettingSpec("output_cell", "text", "", "formula model: the cell whose formula is the output, "
                "e.g. Model!B7 (its references reach the Contributors' Nominal cells)",
                models=FORMULA, group="Formula"),
    SettingSpec("length_unit", "choice", "", "Unit of lengths given without one (default: the "
                "output unit when it is a length, else mm)", choices=UNITS),
    SettingSpec("general_tolerance", "text", "", "General tolerance class of ISO 2768-1 (f, m, c "
                "or v, e.g. ISO 2768-m) for the rows that give no band: +- the class's deviation "
                "for the row's Nominal (each such row is named in the warnings)"),
    SettingSpec("band_convention", "choice", "", "Lower/Upper are deviations from the nominal, "
                "absolute limits, or auto (limits when every row reads so)", default="auto",
                choices=("auto", "deviation", "limits")),
    SettingSpec("hidden_rows", "choice", "", "Hidden rows of the contributors table (hidden "
                "by hand or by an autofilter): exclude (the table as a person sees it, as "
                "Excel's SUBTOTAL(109) does) or include (counted, as SUM does); either way a "
                "warning names them", default="exclude", choices=("exclude", "include")),
    SettingSpec("hidden_columns", "choice", "", "Hidden columns the reader would use: exclude "
                "(not read, as a person sees the table) or include; either way a warning names "
                "them", default="exclude", choices=("exclude", "include")),
    # RV geometry, paper Table 2
    SettingSpec("ratio", "number", "", "Total ratio i (checked against 1 + z2/z1*Zp)", RV,
                group="Geometry"),
    SettingSpec("pin_circle_radius", "number", "mm", "Pin centre circle radius rp", RV,
                required=RV, group="Geometry"),
    SettingSpec("pin_radius", "number", "mm", "Pin radius rrp", RV, required=RV,
                group="Geometry"),
    SettingSpec("eccentricity", "number", "mm", "Eccentricity e", RV, required=RV,
                group="Geometry"),
    SettingSpec("cycloid_teeth", "integer", "", "Cycloid teeth Zc", RV, required=RV,
                group="Geometry"),
    SettingSpec("pin_count", "integer", "", "Pins Zp (default Zc + 1)", RV, group="Geometry"),
    SettingSpec("shortening_coefficient", "number", "",
                "K1 (checked against e*Zp/rp; leave blank to derive)", RV, group="Geometry"),
    SettingSpec("sun_teeth", "integer", "", "Sun teeth z1", RV, required=RV, group="Geometry"),
    SettingSpec("planet_teeth", "integer", "", "Planet teeth z2", RV, required=RV,
                group="Geometry"),
    SettingSpec("module", "number", "mm", "Module m of the involute stage", RV, required=RV,
                group="Geometry"),
    SettingSpec("pressure_angle", "number", "deg", "Pressure angle alpha", RV, default=20.0,
                group="Geometry"),
    SettingSpec("center_distance", "number", "mm",
                "First-stage centre distance a0 (checked against m(z1+z2)/2)", RV,
                group="Geometry"),
    SettingSpec("equidistant_modification", "number", "mm",
                "Equidistant modification d_rrp (negative recommended)", RV, default=0.0,
                group="Profile"),
    SettingSpec("shift_modification", "number", "mm",
                "Shift modification d_rp (negative recommended)", RV, default=0.0,
                group="Profile"),
    SettingSpec("kn", "number", "", "Kn of the eccentricity error (docs/model.md, Stage 2: about 0)", RV,
                default=0.0, group="Profile"),
    SettingSpec("stagger_angle", "number", "arcmin",
                "Stagger angle delta' of the two cycloid wheels", RV, default=0.0,
                group="Stagger"),
    SettingSpec("max_preload", "number", "arcmin",
                "Largest acceptable stage-2 preload with a stagger (blank: no limit)", RV,
                group="Stagger"),
    SettingSpec("stagger_fraction", "fraction", "",
                "Design a stagger angle: share of units whose stage-2 clearance it removes "
                "(blank: no design)", RV, group="Stagger"),
    # allocation
    SettingSpec("method", "choice", "", "Tolerance allocation method (none: evaluate only)",
                default="none", choices=METHODS, group="Allocation"),
    SettingSpec("criterion", "choice", "", "What the allocated bands must meet",
                default="worst-case", choices=CRITERIA, group="Allocation"),
    SettingSpec("yield_target", "fraction", "",
                "Yield for the statistical criterion (0.9973 or 99.73%)", default=0.9973,
                group="Allocation"),
    SettingSpec("joint_yield_target", "fraction", "",
                "Yield every output of an Outputs sheet must reach together (blank: none)",
                GENERAL, group="Allocation"),
    SettingSpec("optimise_profile", "yes-no", "", "Run the profile modification optimiser", RV,
                default="no", choices=YES_NO, group="Profile"),
    SettingSpec("profile_target", "number", "mm",
                "Target normal clearance l of the optimiser (or a 'Profile target' sheet)", RV,
                default=0.01, group="Profile"),
    SettingSpec("profile_points", "integer", "", "Sample points over [0, pi]", RV,
                default=181, group="Profile"),
    SettingSpec("min_modification_backlash", "number", "arcmin",
                "Lower bound g4 on the modification backlash", RV, default=0.0,
                group="Profile"),
    # Monte Carlo
    SettingSpec("yield_method", "choice", "", "How the yield is estimated",
                default="monte-carlo", choices=YIELD_METHODS, group="Yield"),
    SettingSpec("samples", "integer", "", "Monte Carlo samples", default=100_000,
                group="Yield"),
    SettingSpec("seed", "integer", "", "Random seed (blank: a fresh seed, recorded)",
                group="Yield"),
    SettingSpec("rare_yield", "yes-no", "",
                "Also estimate each side's failure rate at ppm with its 95 % interval (exact, "
                "Monte Carlo or importance sampling, FORM / SORM beside; run --rare)",
                default="no", choices=YES_NO, group="Yield"),
    SettingSpec("sobol", "yes-no", "",
                "Also compute each contributor's Sobol first-order and total indices with "
                "95 % intervals, beside the linear variance shares (independent rows; "
                "run --sobol)",
                default="no", choices=YES_NO, group="Yield"),
    SettingSpec("group_correlation", "number", "",
                "Correlation rho (-1 to 1) of every two rows that share a Correlation group "
                "(one lot, one setup); a pair on the Correlation sheet overrides it",
                models=("linear", "rv-reducer"), group="Yield"),
    SettingSpec("max_seconds", "number", "s",
                "Longest the Monte Carlo may run: a run estimated longer is refused before it "
                "starts, one that reaches it is stopped", default=300.0, group="Yield"),
    # the title block of the report as the document of a design review (blank: a blank line)
    SettingSpec("drawing_number", "text", "", "Drawing or assembly number the stack belongs to",
                group="Review"),
    SettingSpec("revision", "text", "", "Revision of the drawing", group="Review"),
    SettingSpec("requirement", "text", "", "The requirement the window stands for, in words",
                group="Review"),
    SettingSpec("requirement_source", "text", "", "Where the requirement comes from (a "
                "specification, a customer drawing)", group="Review"),
    SettingSpec("analyst", "text", "", "Who made the analysis", group="Review"),
    SettingSpec("checker", "text", "", "Who checked it", group="Review"),
    SettingSpec("approver", "text", "", "Who approved it", group="Review"),
    SettingSpec("review_date", "text", "", "Date of the review", group="Review"),
)

#: the Settings keys of the report's title block, in its order
TITLE_BLOCK_KEYS = ("drawing_number", "revision", "requirement", "requirement_source",
                    "analyst", "checker", "approver", "review_date")

SETTINGS_BY_KEY = {s.key: s for s in SETTINGS}

#: the labels of a sheet's own title block that give the review keys (read where the Settings
#: leave a key blank, tolalloc.layout.review_title_block), by key: English, then German (the
#: words of the Schriftfeld, DIN EN ISO 7200: Zeichnungsnummer, Änderungsindex, Erstellt,
#: Geprüft, Freigegeben, Datum). Compared after :func:`header_key`, as headers are.
TITLE_BLOCK_LABELS: dict[str, dict[str, tuple[str, ...]]] = {
    "en": {
        "drawing_number": ("drawing no", "drawing number", "drawing", "dwg no", "dwg",
                           "assembly no", "assembly number", "drawing / assembly",
                           "drawing / assembly no"),
        "revision": ("rev", "revision", "rev no", "revision no", "revision level"),
        "requirement": ("requirement", "functional requirement", "design requirement"),
        "requirement_source": ("requirement source", "source of requirement",
                               "source of the requirement", "specification", "spec"),
        "analyst": ("analyst", "prepared by", "prepared", "author", "created by",
                    "analysed by", "analyzed by", "calculated by"),
        "checker": ("checker", "checked by", "checked", "reviewed by", "reviewer",
                    "verified by"),
        "approver": ("approver", "approved by", "approved", "released by"),
        "review_date": ("date", "review date", "date of review", "analysis date"),
    },
    "de": {
        "drawing_number": ("zeichnungsnummer", "zeichnungs nr", "zeichnung nr", "zeichnung",
                           "baugruppe", "baugruppen nr", "sachnummer"),
        "revision": ("änderungsindex", "änderungsstand", "index", "revisionsstand"),
        "requirement": ("anforderung", "funktionsanforderung"),
        "requirement_source": ("quelle der anforderung", "anforderungsquelle", "lastenheft",
                               "spezifikation"),
        "analyst": ("erstellt", "erstellt von", "bearbeiter", "bearbeitet", "berechnet von"),
        "checker": ("geprüft", "geprüft von", "prüfer", "kontrolliert"),
        "approver": ("freigegeben", "freigegeben von", "freigabe", "genehmigt"),
        "review_date": ("datum", "prüfdatum"),
    },
}


def _title_block_vocabulary() -> dict[str, str]:
    found: dict[str, str] = {}
    for language in TITLE_BLOCK_LABELS.values():
        for key, spellings in language.items():
            for spelling in spellings:
                label = header_key(spelling)[0]
                if found.get(label, key) != key:
                    raise AssertionError(f"title block label {spelling!r} names both "
                                         f"{found[label]} and {key}")
                found[label] = key
    return found


#: the sheets that may hold the title block besides the table's own (above, beside or below
#: the table): a cover sheet, by its name (compared after :func:`normalise`). Other sheets
#: (measurements, tolalloc's result sheets) are not searched: a 'Date' there is a datum.
COVER_SHEETS = ("Cover", "Cover sheet", "Cover page", "Title", "Title page", "Title sheet",
                "Title block", "Front page", "Deckblatt", "Titelblatt", "Titelseite",
                "Schriftfeld")

# Settings sheet columns
KEY_HEADER, VALUE_HEADER, UNIT_HEADER, NOTE_HEADER = "Key", "Value", "Unit", "Note"

#: spellings accepted in the Settings Unit column, by canonical unit
UNIT_SPELLINGS = {"arcmin": ("arcmin", "'", "′", "min"), "deg": ("deg", "°", "degree", "degrees"),
                  "mm": ("mm",)}


@dataclass(frozen=True)
class ColumnSpec:
    """One ``Contributors`` column.

    field : the Contributor attribute it fills (or, for the reading-only columns, the
        reader's own field)
    kind : 'text' | 'number' | 'length' (a deviation: converted by the header's, the row's or
        the sheet's unit) | 'size' (an absolute size: the header's or the sheet's unit) |
        'tolerance' (tolerance text) | 'fit' (an ISO 286 or ISO 2768-1 class, tolalloc.fits) |
        'sign' | 'count' (a positive whole number) | 'choice' | 'yes-no'
    aliases : other spellings a supplier's sheet uses for it (matched by :func:`header_key`)
    """

    header: str
    field: str
    kind: str
    description: str
    required: bool = False
    choices: tuple[str, ...] = ()
    group: str = "Input"
    width: float = 12.0
    aliases: tuple[str, ...] = ()


COLUMNS: tuple[ColumnSpec, ...] = (
    ColumnSpec("ID", "id", "text", "Unique name; known RV IDs take their sensitivity from the model",
               required=True, width=30,
               aliases=("item", "item no", "item number", "no", "nr", "number", "#", "pos", "position",
                        "balloon", "balloon no", "balloon number", "char", "char no",
                        "characteristic", "characteristic no", "characteristic number", "ref",
                        "ref no", "reference", "feature", "feature id", "name", "dim", "dim no",
                        "dimension no", "dimension id", "contributor", "tag", "symbol")),
    ColumnSpec("Description", "description", "text", "What the error is", width=40,
               aliases=("desc", "descr", "dimension", "feature description",
                        "characteristic description", "part", "part name", "part description",
                        "text", "title")),
    ColumnSpec("Stage", "stage", "text", "rv-reducer: 1, 2 or 3; linear: a free label", width=8,
               aliases=("group", "stage no", "level", "subassembly", "assembly")),
    ColumnSpec("Nominal", "nominal", "size", "Nominal value of the dimension (default 0)",
               aliases=("nom", "nominal size", "nominal dimension", "nominal value", "basic",
                        "basic size", "basic dimension", "nominal mean")),
    ColumnSpec("Lower", "lower", "length", "Lower end of the deviation band", required=True,
               aliases=("lower deviation", "lower dev", "low dev", "ei", "deviation lower",
                        "lower band", "band lower")),
    ColumnSpec("Upper", "upper", "length", "Upper end of the deviation band", required=True,
               aliases=("upper deviation", "upper dev", "high dev", "es", "deviation upper",
                        "upper band", "band upper")),
    ColumnSpec("Unit", "unit", "choice", "Unit of the deviations in this row (mm default, um, in, "
               "mil)", choices=UNITS, width=8, aliases=("units", "uom", "unit of measure")),
    ColumnSpec("Distribution", "distribution", "choice", "uniform (default), normal, ...",
               choices=DISTRIBUTIONS, width=16,
               aliases=("dist", "distr", "distribution type", "pdf", "statistical distribution")),
    ColumnSpec("Cp", "cp", "number", "Process capability Cp (normal rows)", width=8),
    ColumnSpec("Cpk", "cpk", "number", "Process capability Cpk (normal rows)", width=8),
    ColumnSpec("Shift", "shift_direction", "shift", "Where a Cp/Cpk process mean sits: up (toward "
               "Upper), down (toward Lower), or the signed mean offset from the band centre; "
               "blank: both sides are evaluated and the worse reported", width=9,
               aliases=("mean shift", "shift direction", "offset", "mean offset", "bias",
                        "process shift", "process offset")),
    ColumnSpec("Sensitivity", "sensitivity", "number",
               "Output change per unit change of the dimension (an output that is a length: 1 "
               "adds, -1 subtracts; else output unit per mm); blank where the model gives it",
               width=14,
               aliases=("sens", "sensitivity coefficient", "sensitivity factor", "coefficient",
                        "coeff", "factor", "multiplier", "gain", "influence",
                        "transfer coefficient", "dy/dx")),
    ColumnSpec("Supplier", "supplier", "text", "Who makes the part", width=16,
               aliases=("vendor", "source", "maker", "manufacturer", "made by", "supplied by")),
    ColumnSpec("Notes", "notes", "text", "Free text", width=30,
               aliases=("note", "comment", "comments", "remark", "remarks")),
    ColumnSpec("Min width", "min_width", "length", "Narrowest band the process can hold",
               group="Allocation", aliases=("minimum width", "min band", "min tolerance")),
    ColumnSpec("Envelope lower", "envelope_lower", "length",
               "The allocated band must stay above this", group="Allocation", width=15,
               aliases=("env lower", "lower envelope")),
    ColumnSpec("Envelope upper", "envelope_upper", "length",
               "The allocated band must stay below this", group="Allocation", width=15,
               aliases=("env upper", "upper envelope")),
    ColumnSpec("Locked", "locked", "yes-no", "yes: allocation keeps this band",
               choices=YES_NO, group="Allocation", width=8, aliases=("lock", "fixed", "frozen")),
    ColumnSpec("Cost model", "cost_model", "choice", "reciprocal-power (A + B/w^k) or exponential",
               choices=COST_MODELS, group="Allocation", width=18),
    ColumnSpec("Cost A", "cost_a", "number", "Fixed cost A", group="Allocation", width=9),
    ColumnSpec("Cost B", "cost_b", "number", "Cost coefficient B", group="Allocation", width=9),
    ColumnSpec("Cost k", "cost_k", "number", "Exponent k (1 reciprocal, 2 Spotts)",
               group="Allocation", width=9),
    ColumnSpec("Cost tau", "cost_tau", "number", "Exponential cost width scale (row unit)",
               group="Allocation", width=9),
    ColumnSpec(GROUP_HEADER, "group", "text", "Rows made in one lot or on one setup: the same "
               "label correlates them with the Settings' group_correlation (linear and "
               "rv-reducer models)", group="Correlation", width=16,
               aliases=("lot", "lot no", "lot number", "batch", "setup", "correlation")),
)

#: columns a supplier's sheet may use instead of Lower / Upper / Sensitivity; the reader
#: turns them into the template's fields (they are not in the template)
READING_COLUMNS: tuple[ColumnSpec, ...] = (
    ColumnSpec("Tol +", "tol_plus", "length", "Tolerance above nominal",
               aliases=("+tol", "plus tol", "tol plus", "upper tol", "upper tolerance",
                        "tolerance +", "+ tolerance", "plus tolerance", "positive tolerance",
                        "tol up", "tolerance upper", "tol upper", "tolerance max", "tol max",
                        "tolerance plus", "deviation +", "dev +", "+dev")),
    ColumnSpec("Tol -", "tol_minus", "length", "Tolerance below nominal (with or without its sign)",
               aliases=("-tol", "minus tol", "tol minus", "lower tol", "lower tolerance",
                        "tolerance -", "- tolerance", "minus tolerance", "negative tolerance",
                        "tol down", "tolerance lower", "tol lower", "tolerance min", "tol min",
                        "tolerance minus", "deviation -", "dev -", "-dev")),
    ColumnSpec("Tolerance", "tolerance", "tolerance", "Tolerance text: ±0.02, +0.05/-0 or "
               "0.250 +/-0.005", aliases=("tol", "±", "+/-", "tolerance ±", "tol ±", "± tol",
                                          "+/- tol", "tolerance +/-", "bilateral tolerance",
                                          "plus minus", "± tolerance")),
    ColumnSpec("Fit", "fit", "fit", "An ISO 286 tolerance class (H7, g6, Ø25 H7) or an ISO 2768-1 "
               "class (ISO 2768-m): the band from the standard's tables at the row's Nominal",
               aliases=("iso fit", "fit class", "tolerance class", "tol class", "iso tolerance",
                        "iso tolerance class", "general tolerance")),
    ColumnSpec(TYPE_HEADER, "row_type", "text", "band (default), position, runout, profile, "
               "form, orientation or float, or a characteristic (flatness, TIR, ...): the "
               "Tolerance then holds the geometric tolerance (Ø0.05 MMC A B, 0.02), read into "
               "its equivalent band (docs/model.md section 12)", aliases=TYPE_ALIASES),
    ColumnSpec(FEATURE_SIZE_HEADER, "feature_size", "text", "The size limits of a feature "
               "positioned at MMC or LMC (Ø10 H7, 10.0..10.6, 10 +0.6/0): its bonus",
               aliases=FEATURE_SIZE_ALIASES),
    ColumnSpec("Min limit", "min_limit", "size", "Smallest acceptable size (absolute)",
               aliases=("min", "minimum", "lsl", "lower limit", "lower spec limit",
                        "lower specification limit", "min size", "minimum size", "low limit",
                        "min value", "lower spec", "limits min", "limit min", "size min",
                        "limit lower", "limits lower", "lower size")),
    ColumnSpec("Max limit", "max_limit", "size", "Largest acceptable size (absolute)",
               aliases=("max", "maximum", "usl", "upper limit", "upper spec limit",
                        "upper specification limit", "max size", "maximum size", "high limit",
                        "max value", "upper spec", "limits max", "limit max", "size max",
                        "limit upper", "limits upper", "upper size")),
    ColumnSpec("Qty", "quantity", "count", "How many identical parts the row stands for: n "
               "independent parts in the chain (nominal x n, worst-case band x n, variance x n); "
               "blank: 1", aliases=("quantity", "qty per assembly", "quantity per assembly",
                                    "no off", "number off", "count", "pcs", "pieces", "anzahl",
                                    "menge", "stk", "stück")),
    ColumnSpec("Direction", "direction", "sign", "+1 / + if the dimension adds to the output, "
               "-1 / - if it subtracts (a unit sensitivity)",
               aliases=("dir", "sign", "sense", "+/- sign", "vector", "polarity")),
)

COLUMNS_BY_KEY = {normalise(c.header): c for c in COLUMNS}
COLUMNS_BY_HEADER = {c.header: c for c in COLUMNS}
REQUIRED_COLUMNS = tuple(c.header for c in COLUMNS if c.required)

# Profile target sheet (optional): the optimiser's target clearance per point
PROFILE_TARGET_HEADERS = ("Phi", "Target")  # [deg], [mm]


def parse_yes_no(value: object) -> bool | None:
    """yes/no, true/false, 1/0, y/n -> bool; None if not recognised."""
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ("yes", "y", "true", "1", "x"):
        return True
    if text in ("no", "n", "false", "0", ""):
        return False
    return None



# --------------------------------------------------------------------------------------
# Reading strangers' sheets: header spellings and choice synonyms
# --------------------------------------------------------------------------------------

_HEADER_UNIT = re.compile(r"\s*[\[(]\s*([^\])]*?)\s*[\])]\s*$")
#: a unit after a slash, as ISO 80000-1 (7.1) and GB 3101 head table columns (``Nennmaß / mm``,
#: ``上偏差/mm``), or a bare trailing percent sign (``Tol %``, ``Toleranz in %``)
_SLASH_UNIT = re.compile(r"\s*/\s*(mm|µm|μm|um|in|mil|%)\s*$|(?:\s+in)?\s*(%)\s*$")
#: a word broken at a line break by a hyphen (``Empfind-\nlichkeit``)
_HYPHENATED = re.compile(r"(?<=[^\W\d_])-[ \t]*[\r\n]+\s*(?=[^\W\d_])")


def _without_accents(text: str) -> str:
    """Latin letters without their accents (``Repère`` = ``Repere``, ``Désignation`` =
    ``Designation``): people type either; kana voicing marks (U+3099) are kept."""
    import unicodedata

    decomposed = unicodedata.normalize("NFD", text)
    return unicodedata.normalize("NFC", re.sub("[\u0300-\u036f]", "", decomposed))


def header_key(text: object) -> tuple[str, str | None]:
    """(comparable key, text in trailing brackets) of a column header as a supplier writes it.

    Signs keep their meaning (``Tol -`` -> ``tol_minus``, ``+Tol`` -> ``plus_tol``, ``±`` ->
    ``pm``), punctuation goes (``Char. No.`` -> ``char_no``, ``Sens.`` -> ``sens``), words are
    joined by ``_``, line breaks are spaces (a word hyphenated at one is joined). Full-width
    forms are folded (NFKC: ``ＩＤ`` = ``ID``), case is folded (``Nennmaß`` = ``NENNMASS``) and
    accents are dropped (``Tolérance`` = ``Tolerance``). The bracket text is returned whatever
    it is (a unit such as ``um``, or ``±``; a unit after a slash, ``Nennmaß / mm``, or a
    trailing ``%`` counts as one); the caller decides.
    """
    import unicodedata

    raw = unicodedata.normalize("NFKC", str(text)).strip()
    raw = _without_accents(_HYPHENATED.sub("", raw)).casefold()
    bracket = None
    match = _HEADER_UNIT.search(raw) or _SLASH_UNIT.search(raw)
    if match and match.start() > 0:
        bracket = next(group for group in match.groups() if group is not None)
        raw = raw[:match.start()]
    raw = raw.replace("±", " pm ").replace("+/-", " pm ").replace("+-", " pm ")
    raw = raw.replace("#", " number ").replace("+", " plus ")
    raw = re.sub(r"(?<![^\W_]|\.)-|-(?![^\W_])", " minus ", raw)  # not in 'Pos.-Nr.'

    raw = re.sub(r"[-_/.:,;'\"]+", " ", raw)
    key = "_".join(raw.split())
    return key, bracket


#: headers in the languages of the supply chain, by field. The tolerance terms are those of
#: the national versions of ISO 286-1:2010 and their predecessors, so a sheet written to
#: either edition reads:
#:
#: * de: DIN EN ISO 286-1:2010-11 (Nennmaß, oberes / unteres Grenzabmaß, Toleranz, Höchst- /
#:   Mindestmaß); DIN ISO 286-1:1990 and DIN 7182 (oberes / unteres Abmaß, Größt- / Kleinstmaß)
#: * fr: NF EN ISO 286-1:2010 (taille nominale, écart limite supérieur / inférieur, tolérance,
#:   limite supérieure / inférieure de taille); NF EN 20286-1:1993 (cote / dimension
#:   nominale, écart supérieur / inférieur, cote maxi / mini)
#: * it: UNI EN ISO 286-1:2010 (dimensione nominale, scostamento (limite) superiore /
#:   inferiore, tolleranza, dimensione massima / minima)
#: * es: UNE-EN ISO 286-1:2011 (tamaño nominal, desviación (límite) superior / inferior,
#:   tolerancia); UNE-EN 20286-1:1996 (medida nominal, diferencia superior / inferior,
#:   medida máxima / mínima)
#: * zh: GB/T 1800.1-2020 and -2009 (公称尺寸, 上极限偏差, 下极限偏差, 公差, 上 / 下极限尺寸);
#:   GB/T 1800.1-1997 (基本尺寸, 上偏差, 下偏差, 最大 / 最小极限尺寸); GB/T 5847-2004,
#:   dimension chains (传递系数, the transfer coefficient: our sensitivity)
#: * ja: JIS B 0401-1:2016 (図示サイズ, 上の許容差, 下の許容差, サイズ公差, 上 / 下の許容サイズ);
#:   JIS B 0401-1:1998 (基準寸法, 上の寸法許容差, 下の寸法許容差, 寸法公差, 最大 / 最小許容寸法)
#:
#: The Feature size column (the limits of a feature of size, for the bonus of a position at
#: MMC / LMC) takes the words for a feature of size of the national versions of ISO
#: 14405-1 / ISO 2692 (Größenmaßelement, élément de taille, elemento dimensionale, elemento
#: de tamaño, 尺寸要素, サイズ形体) and everyday phrasings, as recalled (not checked against
#: those texts). The other words (item, description, type, direction, unit, supplier,
#: notes, 名义尺寸, 呼び寸法) are the everyday words of drawings and inspection reports in
#: each language. Keys are
#: compared after :func:`header_key` (case, accents, full-width forms, dots of
#: abbreviations), so each word is listed once, as it is usually typed.
HEADER_TRANSLATIONS: dict[str, dict[str, tuple[str, ...]]] = {
    "de": {
        "id": ("pos nr", "positionsnummer", "lfd nr", "laufende nummer", "merkmal",
               "merkmal nr", "merkmalsnummer", "maß nr", "maßnummer"),
        "description": ("bezeichnung", "bez", "benennung", "beschreibung",
                        "merkmalsbezeichnung", "bauteil"),
        "nominal": ("nennmaß", "nennwert", "sollmaß", "sollwert"),
        "upper": ("oberes abmaß", "abmaß oben", "abmaß oberes", "oberes grenzabmaß",
                  "grenzabmaß oben", "abmaß es"),
        "lower": ("unteres abmaß", "abmaß unten", "abmaß unteres", "unteres grenzabmaß",
                  "grenzabmaß unten", "abmaß ei"),
        "tol_plus": ("toleranz oben", "obere toleranz", "toleranz +", "toleranz plus",
                     "plustoleranz"),
        "tol_minus": ("toleranz unten", "untere toleranz", "toleranz -", "toleranz minus",
                      "minustoleranz"),
        "tolerance": ("toleranz", "maßtoleranz", "toleranz ±"),
        "fit": ("passung", "toleranzklasse", "iso toleranz", "allgemeintoleranz"),
        "min_limit": ("mindestmaß", "kleinstmaß", "unteres grenzmaß", "grenzmaß unten"),
        "max_limit": ("höchstmaß", "größtmaß", "oberes grenzmaß", "grenzmaß oben"),
        "direction": ("richtung", "vorzeichen", "wirkrichtung"),
        "sensitivity": ("empfindlichkeit", "einflussfaktor"),
        "unit": ("einheit", "maßeinheit"),
        "distribution": ("verteilung", "verteilungsart"),
        "row_type": ("typ", "toleranzart", "art der toleranz", "zeilentyp"),
        "feature_size": ("größenmaßelement", "maß des größenmaßelements", "elementgröße",
                         "grenzmaße des elements"),
        "supplier": ("lieferant", "hersteller"),
        "notes": ("bemerkung", "bemerkungen", "anmerkung", "kommentar", "hinweis"),
    },
    "fr": {
        "id": ("repère", "rep", "n°", "numéro", "n° repère"),
        "description": ("désignation", "désig", "libellé"),
        "nominal": ("cote nominale", "taille nominale", "dimension nominale", "cote nom",
                    "valeur nominale"),
        "upper": ("écart supérieur", "écart sup", "écart limite supérieur"),
        "lower": ("écart inférieur", "écart inf", "écart limite inférieur"),
        "tol_plus": ("tolérance sup", "tolérance supérieure", "tol sup"),
        "tol_minus": ("tolérance inf", "tolérance inférieure", "tol inf"),
        "fit": ("ajustement", "classe de tolérance"),
        "min_limit": ("cote mini", "cote min", "mini", "cote minimale", "dimension minimale",
                      "limite inférieure", "limite inférieure de taille"),
        "max_limit": ("cote maxi", "cote max", "maxi", "cote maximale", "dimension maximale",
                      "limite supérieure", "limite supérieure de taille"),
        "direction": ("signe",),  # 'Sens': HEADERS_BY_CONTENT
        "sensitivity": ("sensibilité", "coefficient d'influence"),
        "unit": ("unité",),
        "distribution": ("loi", "loi de distribution"),
        "row_type": ("type de tolérance", "nature de la tolérance"),  # 'Type': as English
        "feature_size": ("élément de taille", "taille de l'élément", "dimension de l'élément"),
        "supplier": ("fournisseur",),
        "notes": ("remarque", "commentaire", "observations"),
    },
    "it": {
        "id": ("rif", "riferimento", "numero"),
        "description": ("descrizione", "denominazione", "denom"),
        "nominal": ("dimensione nominale", "quota nominale", "valore nominale", "quota nom"),
        "upper": ("scostamento superiore", "scostamento limite superiore", "scost sup"),
        "lower": ("scostamento inferiore", "scostamento limite inferiore", "scost inf"),
        "tol_plus": ("tolleranza superiore", "toll sup", "tolleranza +"),
        "tol_minus": ("tolleranza inferiore", "toll inf", "tolleranza -"),
        "tolerance": ("tolleranza", "toll"),
        "min_limit": ("dimensione minima", "quota minima", "quota min", "limite inferiore"),
        "max_limit": ("dimensione massima", "quota massima", "quota max", "limite superiore"),
        "direction": ("direzione", "verso", "segno"),
        "sensitivity": ("sensibilità", "coefficiente di influenza"),
        "unit": ("unità", "unità di misura"),
        "distribution": ("distribuzione",),
        "row_type": ("tipo", "tipo di tolleranza"),
        "feature_size": ("elemento dimensionale", "dimensione dell'elemento"),
        "supplier": ("fornitore",),
        "notes": ("osservazioni", "commento"),
    },
    "es": {
        "id": ("referencia", "número"),
        "description": ("descripción", "denominación", "designación"),
        "nominal": ("tamaño nominal", "medida nominal", "cota nominal", "dimensión nominal",
                    "valor nominal"),
        "upper": ("desviación superior", "desviación límite superior", "diferencia superior",
                  "desv sup"),
        "lower": ("desviación inferior", "desviación límite inferior", "diferencia inferior",
                  "desv inf"),
        "tol_plus": ("tolerancia superior", "tolerancia +"),
        "tol_minus": ("tolerancia inferior", "tolerancia -"),
        "tolerance": ("tolerancia",),
        "min_limit": ("medida mínima", "cota mínima", "cota min"),
        "max_limit": ("medida máxima", "cota máxima", "cota max"),
        "direction": ("dirección", "sentido", "signo"),
        "sensitivity": ("sensibilidad", "coeficiente de influencia"),
        "unit": ("unidad",),
        "distribution": ("distribución",),
        "row_type": ("tipo de tolerancia",),  # 'Tipo': as Italian
        "feature_size": ("elemento de tamaño", "tamaño del elemento", "elemento dimensional"),
        "supplier": ("proveedor", "fabricante"),
        "notes": ("observaciones", "notas", "comentario"),
    },
    "zh": {
        "id": ("序号", "编号", "代号", "尺寸编号"),
        "description": ("名称", "描述", "尺寸名称", "零件名称"),
        "nominal": ("公称尺寸", "基本尺寸", "名义尺寸"),
        "upper": ("上极限偏差", "上偏差", "极限偏差 上", "偏差 上"),
        "lower": ("下极限偏差", "下偏差", "极限偏差 下", "偏差 下"),
        "tol_plus": ("上公差",),
        "tol_minus": ("下公差",),
        "tolerance": ("公差", "尺寸公差"),
        "fit": ("配合", "公差带", "公差带代号"),
        "min_limit": ("下极限尺寸", "最小极限尺寸", "最小尺寸"),
        "max_limit": ("上极限尺寸", "最大极限尺寸", "最大尺寸"),
        "direction": ("方向",),
        "sensitivity": ("传递系数", "灵敏度", "敏感度"),
        "unit": ("单位",),
        "distribution": ("分布", "分布类型"),
        "row_type": ("类型", "公差类型", "公差项目"),
        "feature_size": ("尺寸要素", "要素尺寸"),
        "supplier": ("供应商",),
        "notes": ("备注",),
    },
    "ja": {
        "id": ("番号", "記号", "寸法番号"),
        "description": ("品名", "部品名", "寸法名"),  # 名称: as zh
        "nominal": ("図示サイズ", "基準寸法", "呼び寸法"),
        "upper": ("上の許容差", "上の寸法許容差", "上許容差", "許容差 上"),
        "lower": ("下の許容差", "下の寸法許容差", "下許容差", "許容差 下"),
        "tolerance": ("寸法公差", "サイズ公差"),  # 公差: as zh
        "min_limit": ("下の許容サイズ", "最小許容寸法"),
        "max_limit": ("上の許容サイズ", "最大許容寸法"),
        "direction": ("符号",),  # 方向: as zh
        "sensitivity": ("感度", "影響係数"),
        "unit": ("単位",),
        "row_type": ("公差の種類", "公差種類"),
        "feature_size": ("サイズ形体", "形体のサイズ"),
        "supplier": ("仕入先",),
        "notes": ("備考",),
    },
}

#: header keys whose column the cells decide: French 'Sens' is the direction (cells of + and -)
#: where English 'Sens.' abbreviates the sensitivity (numbers). Read as the sensitivity
#: unless every filled cell is a bare sign; a 1 / -1 column reads the same either way.
HEADERS_BY_CONTENT: dict[str, str] = {"sens": "direction"}


def _vocabulary() -> dict[str, ColumnSpec]:
    found: dict[str, ColumnSpec] = {}
    by_field = {spec.field: spec for spec in COLUMNS + READING_COLUMNS}
    spellings = [(spec, spelling) for spec in COLUMNS + READING_COLUMNS
                 for spelling in (spec.header, *spec.aliases)]
    spellings += [(by_field[name], spelling) for language in HEADER_TRANSLATIONS.values()
                  for name, words in language.items() for spelling in words]
    for spec, spelling in spellings:
        key, bracket = header_key(spelling)
        if bracket is not None:
            raise AssertionError(f"header spelling {spelling!r} reads as {key!r} [{bracket}]")
        if found.get(key, spec) is not spec:
            raise AssertionError(f"header spelling {spelling!r} names both "
                                 f"{found[key].header} and {spec.header}")
        found[key] = spec
    return found


#: header key -> the column it names (every spelling of every column)
HEADER_VOCABULARY: dict[str, ColumnSpec] = _vocabulary()
#: title-block label key (:func:`header_key`) -> the review Settings key it gives
TITLE_BLOCK_VOCABULARY: dict[str, str] = _title_block_vocabulary()
READING_COLUMNS_BY_FIELD = {c.field: c for c in COLUMNS + READING_COLUMNS}

#: other words for the values of choice settings and columns, by canonical choice
CHOICE_SYNONYMS: dict[str, tuple[str, ...]] = {
    "normal": ("gaussian", "gauss", "norm", "normally distributed", "bell"),
    "uniform": ("rectangular", "flat", "equal", "even"),
    "triangular": ("triangle", "tri"),
    "truncated-normal": ("truncated", "truncated gaussian", "cut normal"),
    "rayleigh": ("radial",),
    "worst-case": ("wc", "worst case", "arithmetic", "wca", "extreme"),
    "statistical": ("rss", "stat", "statistic", "root sum square", "root-sum-square",
                    "rss statistical"),
    "least-cost": ("cost", "minimum cost", "min cost", "least cost"),
    "monte-carlo": ("mc", "monte carlo", "simulation"),
    "rv-reducer": ("rv", "rv reducer"),
    "linear": ("linear stack", "1d", "1-d", "chain"),
}
