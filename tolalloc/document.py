"""The run document (``tolalloc run --json``) and the batch document (``tolalloc batch
--json``, ``summary.json``) defined once: their sections as TypedDicts, the JSON Schema
generated from them, its limits, and the check that a document read back holds them.

Every producer (:func:`tolalloc.report.to_dict`, the batch) and consumer (the results
workbook's writer, the report's read-back and view, the API, the batch summary) spells a
key as it is written here. A section decorated with :func:`open_section` may carry keys
not listed (a model's own diagnostics, e.g. ``profile.paper_comparison``); every other
object holds only its listed keys. :data:`DOCUMENT_VERSION` is raised when a key is
renamed or removed or changes meaning; a document without ``document_version`` was written
before it existed (version 0: its design errors are warnings that start with
:data:`LEGACY_ERROR_PREFIX`) and is read back upgraded by :func:`upgrade`; a higher version
than this tolalloc knows is refused.

A message of a run (:class:`Message`) has a level: ``error`` (an error of the design, e.g.
a nominal interference) or ``warning`` (a reading or a result that may be wrong). The
document lists them by level, as readable text: ``errors`` and ``warnings``.

:func:`check` reads a parsed document against :func:`json_schema` (the subset of JSON
Schema 2020-12 it generates: ``type``, ``properties``, ``required``,
``additionalProperties``, ``items``, ``minItems``, ``maxItems``, ``minimum``,
``maximum``, ``maxLength``, ``enum``, ``anyOf``) and
the limits below, and lists every problem with its JSON path.
"""

import math
import types
import typing
from dataclasses import dataclass
from typing import Annotated, Any, Literal, NotRequired, Required, TypedDict, Union

#: the version of the document's layout this tolalloc writes and reads (module docstring)
DOCUMENT_VERSION = 1
#: how a design error started in a document of version 0 (a warning with this prefix)
LEGACY_ERROR_PREFIX = "ERROR: "

#: the levels of a run's messages
ERROR, WARNING = "error", "warning"

# limits of a document read back (a report of another company's JSON); tolalloc's own
# documents stay far below them (a Monte Carlo histogram has 50 bins, a profile 361 points)
#: the largest JSON document read back [bytes]
MAX_DOCUMENT_BYTES = 64 * 1024 * 1024
#: the most bins of a histogram
MAX_HISTOGRAM_BINS = 10_000
#: the most items of any other list
MAX_ITEMS = 100_000
#: the longest text
MAX_TEXT = 100_000
#: the deepest nesting of objects and lists
MAX_DEPTH = 32
#: the most problems :func:`problems` lists before it stops
MAX_PROBLEMS = 20


@dataclass(frozen=True)
class Message:
    """One message of a run: ``level`` ERROR or WARNING, ``text`` as shown to a person."""

    level: Literal["error", "warning"]
    text: str


def error(text: str) -> Message:
    return Message(ERROR, text)


def warning(text: str) -> Message:
    return Message(WARNING, text)


@dataclass(frozen=True)
class Items:
    """``Annotated[list[...], Items(most)]``: a list of ``least`` to ``most`` items."""

    most: int
    what: str = "items"
    least: int = 0


@dataclass(frozen=True)
class Bounds:
    """``Annotated[Number, Bounds(low, high, what)]``: a number from ``low`` to ``high``
    (None: no upper bound)."""

    low: float
    high: float | None = None
    what: str = ""


_OPEN: set[type] = set()


def open_section(cls):
    """Mark a TypedDict whose object may carry keys it does not list."""
    _OPEN.add(cls)
    return cls


# ---------------------------------------------------------------------------------------------
# the sections
# ---------------------------------------------------------------------------------------------

Number = float | int | None  # json_safe writes nan and inf as null
#: a fraction of units or of a variance: a yield, a tail, a target, a share
Share = Annotated[Number, Bounds(0.0, 1.0, "a share")]
Pair = Annotated[list[Share], Items(2, "ends", least=2)]  # a share's interval [low, high]
Interval = Annotated[list[Number], Items(2, "ends", least=2)]  # [low, high]
Numbers = list[Number]
#: what a figure is drawn from: numbers, never null
Points = list[float | int]
Count = Annotated[int, Bounds(0, None, "a count")]
Texts = list[str]


#: "yield" is a Python keyword: the sections with a yield take it from this base
_Yield = TypedDict("_Yield", {"yield": Share}, total=False)


class Tool(TypedDict):
    name: str
    version: str | None


class Range(TypedDict):
    min: Number
    max: Number


class Verdict(_Yield, total=False):
    status: str
    reason: str | None
    basis: str | None
    bands: str | None
    yield_target: Share
    actions: Texts
    notes: Texts
    worst_case: Range | None
    statistical_range: Range | None
    yield_ci95: Pair | None
    yield_method: str | None


class Limits(TypedDict):
    lower: Number
    upper: Number


class StageRange(Range, total=False):
    #: the maximum as the results workbook's note gives it (a document read back from a
    #: workbook, tolalloc.htmlreport.readback: 4 significant digits)
    max_text: str | None


class WorstCase(TypedDict, total=False):
    min: Number
    max: Number
    stages: dict[str, StageRange]


class Rss(TypedDict, total=False):
    mean: Number
    sigma: Number
    min: Number
    max: Number
    k: Number


class ModifiedRss(TypedDict, total=False):
    factor: Number
    min: Number
    max: Number


class StatisticalMoments(TypedDict, total=False):
    """The statistical stack's numbers, first-order or simulated."""

    mean: Number
    sigma: Number
    cp: Number
    cpk: Number
    z_upper: Number
    z_lower: Number
    predicted_yield: Share
    dpmo: Number


@open_section
class LinearisedStatistical(StatisticalMoments, total=False):
    """A formula model's first-order statistics, kept beside the simulated ones."""

    mean_order: int


@open_section
class Statistical(StatisticalMoments, total=False):
    # a formula model (tolalloc.formula_model.simulated): what the numbers rest on
    # (first-order, monte-carlo, rare-event), how, why the formula is not linear over the
    # bands, and the first-order numbers where they are replaced
    basis: str
    method: str
    nonlinearity: Texts
    linearised: LinearisedStatistical
    mean_order: int


class Contributor(TypedDict, total=False):
    id: Required[str]
    description: str | None
    model_id: str | None
    stage: int | str | None
    sensitivity: Number
    sensitivity_source: str | None
    sensitivity_from: str | None  # sheet, formula or geometry (tolalloc.report)
    lower: Number
    upper: Number
    nominal: Number
    input_unit: str | None
    band_written: str | None  # the band as the sheet writes it: its cells' text and where
    supplier: str | None
    distribution: str | None
    mean: Number
    sigma: Number
    cp: Number
    cpk: Number
    mean_shift: Number
    variance_share: Number  # a covariance share: below 0 or above 1 with correlated rows
    worst_case_share: Share
    source: str | None  # where a supplier's row was taken from (tolalloc.workflow)


@open_section
class AllocationRow(TypedDict, total=False):
    id: Required[str]
    lower: Number
    upper: Number
    width: Number
    locked: bool
    at_limit: str | None
    kept: bool
    old_lower: Number
    old_upper: Number
    cost: Number
    reason: str | None


@open_section
class Allocation(TypedDict, total=False):
    method: str | None
    criterion: str | None
    status: str | None
    cost: Number
    message: str | None
    rows: list[AllocationRow]
    attempts: list[Any]
    binding_side: str | None
    achieved: dict[str, Number] | None
    solver: str | None


class Histogram(TypedDict):
    edges: Annotated[Points, Items(MAX_HISTOGRAM_BINS + 1, "bin edges", least=2)]
    counts: Annotated[list[Count], Items(MAX_HISTOGRAM_BINS, "bins", least=1)]


class StageSummary(TypedDict, total=False):
    min: Number
    max: Number
    mean: Number
    std: Number


@open_section
class Stagger(_Yield, total=False):
    angle: Number
    yield_ci95: Pair | None
    failures: int | None
    below_lower: Share
    above_upper: Share
    max_preload: Number
    total: dict[str, Any]
    stage2: dict[str, Any]
    preload: dict[str, Any]


class MonteCarlo(_Yield, total=False):
    samples: int | None
    yield_ci95: Pair | None
    interval: str | None
    failures: int | None
    below_lower: Share
    above_upper: Share
    mean: Number
    std: Number
    percentiles: dict[str, Number]
    percentile_resolution: Number
    min: Number
    max: Number
    stages: dict[str, StageSummary]
    variance_share: dict[str, Number]  # covariance shares: may leave [0, 1] by noise
    histogram: Histogram | None
    seed: int | None
    bands: str | None
    stagger: Stagger | None


class CorrelatedPair(TypedDict):
    """Two correlated rows and their rho (tolalloc.correlation), from the Correlation sheet
    or a Correlation group."""

    ids: list[str]
    rho: Number


class Exact(_Yield, total=False):
    mean: Number
    std: Number
    below_lower: Share
    above_upper: Share
    percentiles: dict[str, Number]
    linearised: bool | None
    note: str | None
    error_estimate: Number
    bands: str | None


class RareDesignPoint(TypedDict, total=False):
    beta: Number
    form: Share
    breitung: Share
    hohenbichler: Share
    tvedt: Share
    values: dict[str, Number]


class RareSide(TypedDict, total=False):
    method: str  # exact, monte-carlo, importance-sampling or subset-simulation
    estimate: Share
    ppm: Annotated[Number, Bounds(0.0, 1e6, "parts per million")]
    interval: Pair
    samples: Count
    failures: Count
    effective_samples: Number
    reached: bool
    design_points: list[RareDesignPoint]


class RareYield(_Yield, total=False):
    """tolalloc.rare.RareYield.to_dict and the bands it describes."""

    method: str
    interval: Pair
    ppm_below: Annotated[Number, Bounds(0.0, 1e6, "parts per million")]
    ppm_above: Annotated[Number, Bounds(0.0, 1e6, "parts per million")]
    design_point: dict[str, Number] | None
    note: str
    below: RareSide
    above: RareSide
    bands: str | None
#: a Sobol index's estimate or interval end: a share of the variance, but an estimate near 0
#: or 1 may fall just outside [0, 1]
Index = Number


class SobolRow(TypedDict, total=False):
    id: Required[str]
    first_order: Index
    first_order_interval: Annotated[list[Index], Items(2, "ends", least=2)]
    total: Index
    total_interval: Annotated[list[Index], Items(2, "ends", least=2)]
    variance_share: Share


class Sensitivity(TypedDict, total=False):
    """tolalloc.sensitivity.Sensitivity.to_dict and the bands it describes."""

    method: str  # sobol
    estimator: str
    design: str
    samples: Count
    evaluations: Count
    interval: str
    confidence: Share
    variance: Number
    first_order_sum: Number
    first_order_sum_interval: Annotated[list[Number], Items(2, "ends", least=2)]
    interactions: Number
    rows: list[SobolRow]
    #: where the indices differ from the linear variance shares, as text
    differences: Texts
    bands: str | None


class WhatIfPoint(_Yield, total=False):
    factor: Number  # a common scale factor on every band (WhatIf.scale)
    id: str  # a row, its band halved or at its allocated band (WhatIf.halved, allocated_rows)
    below_lower: Share
    above_upper: Share


class WhatIf(TypedDict, total=False):
    """The yield of the workbook bands as submitted when they change (tolalloc.whatif)."""

    method: str  # exact or monte-carlo
    samples: int | None
    note: str
    scale: list[WhatIfPoint]
    halved: list[WhatIfPoint]
    allocated_rows: list[WhatIfPoint]


class TitleBlock(TypedDict, total=False):
    """The Settings keys of the report's title block (tolalloc.schema.TITLE_BLOCK_KEYS),
    null where the workbook leaves them blank."""

    drawing_number: str | None
    revision: str | None
    requirement: str | None
    requirement_source: str | None
    analyst: str | None
    checker: str | None
    approver: str | None
    review_date: str | None


class Formula(TypedDict, total=False):
    text: str
    where: str | None
    cells: Texts
    warnings: Texts


@open_section
class Profile(TypedDict, total=False):
    phi: Points
    clearance: Points
    target: Points
    curve: dict[str, Points]
    paper_comparison: dict[str, Any]


class Tails(TypedDict):
    """The shares of parts below the lower and above the upper limit (null: an open side)."""

    below_lower: Share
    above_upper: Share


class MeasuredTails(TypedDict, total=False):
    """A measured row's parts outside its limits (tolalloc.capability): observed among the
    values, expected under the normal with the overall and the within sigma, and under the
    fitted skewed law (null where the Monte Carlo draws a normal or the values)."""

    observed: Tails
    expected_overall: Tails
    expected_within: Tails
    expected_fit: Tails | None


@open_section
class MeasuredRow(TypedDict, total=False):
    id: Required[str]
    supplier: str | None
    n: int | None
    mean: Number
    std: Number
    cp: Number
    cpk: Number
    pp: Number
    ppk: Number
    cp_ci95: Interval | None
    cpk_ci95: Interval | None
    pp_ci95: Interval | None
    ppk_ci95: Interval | None
    distribution: str | None
    below_cpk_target: bool | None
    warning: str | None
    details: dict[str, Any]
    values: Points  # the measured deviations from nominal [mm], in production order
    tails: MeasuredTails


@open_section
class FileRecord(TypedDict, total=False):
    path: str
    sha256: str | None
    role: str | None


@open_section
class Measured(TypedDict, total=False):
    cpk_target: Number
    rows: list[MeasuredRow]
    files: list[FileRecord]
    warnings: Texts


@open_section
class AsMeasured(_Yield, total=False):
    rows: Texts
    samples: int | None
    seed: int | None
    yield_ci95: Pair | None
    binomial_ci95: Pair | None
    below_lower: Share
    above_upper: Share
    mean: Number
    std: Number
    failures: int | None
    interval: str | None
    histogram: Histogram | None
    verdict: dict[str, Any] | None
    bootstrap: dict[str, Any] | None


class JointYield(_Yield, total=False):
    """All outputs inside their windows at once (tolalloc.outputs.JointYield)."""

    method: str
    interval: Pair | None
    samples: Count
    failures: dict[str, Share]
    worst: str | None
    confidence: Share


class JointRare(TypedDict, total=False):
    """Bounds on the joint failure rate from every output's rare-event yield
    (tolalloc.outputs.JointFailureBounds)."""

    failure_low: Share
    failure_high: Share
    interval: Pair
    confidence: Share
    worst: str | None
    rates: dict[str, Share]


class OutputAchieved(TypedDict, total=False):
    name: Required[str]
    worst_case_min: Number
    worst_case_max: Number
    mean: Number
    sigma: Number
    lower_margin: Number
    upper_margin: Number
    binds: bool
    alone: str | None


class JointAllocation(TypedDict, total=False):
    """One allocation for every output (tolalloc.allocation.JointAllocation)."""

    method: str | None
    criterion: str | None
    status: str | None
    cost: Number
    message: str | None
    solver: str | None
    attempts: Texts
    rows: list[AllocationRow]
    outputs: list[OutputAchieved]


class OutputRollup(_Yield, total=False):
    """One output's row of the roll-up (tolalloc.verdict.rollup), worst first."""

    name: Required[str]
    unit: str | None
    lower_limit: Number
    upper_limit: Number
    status: str  # of the workbook bands as submitted
    yield_method: str | None
    # of the allocated bands (None without a joint allocation that succeeded)
    allocated_status: str | None
    allocated_yield: Share | None
    allocated_yield_method: str | None
    joint_failure: Share
    #: an rv-reducer output's stage: '1', '2', '3' or 'total' (absent for the other models)
    stage: str


class OutputRun(TypedDict):
    name: str
    #: that output's own run document (a RunDocument, checked as one)
    document: dict[str, Any]


class Outputs(TypedDict, total=False):
    """A workbook with an Outputs sheet: the roll-up, the joint yield, the joint allocation
    and every output's own document; the run document around it is the worst output's."""

    rollup: Required[list[OutputRollup]]
    joint: Required[JointYield]
    joint_exact: JointYield | None
    #: the joint yield against the Settings' joint_yield_target (None without one)
    joint_verdict: Verdict | None
    #: bounds on the joint failure rate where every output has a rare-event yield
    joint_rare: JointRare | None
    allocation: JointAllocation | None
    warnings: list[str]  # the run's own, about the outputs together
    runs: list[OutputRun]


class RunDocument(TypedDict):
    """The ``tolalloc run --json`` document (README, "The JSON document")."""

    tool: NotRequired[Tool]
    document_version: NotRequired[int]
    verdict: NotRequired[Verdict | None]
    allocated_verdict: NotRequired[Verdict | None]
    input: NotRequired[str | None]
    input_sha256: NotRequired[str | None]
    model: NotRequired[str | None]
    unit: NotRequired[str | None]
    limits: Limits
    nominal: NotRequired[dict[str, Number]]
    mean: NotRequired[dict[str, Number]]
    at_mean_inputs: NotRequired[dict[str, Number]]
    worst_case: NotRequired[WorstCase]
    rss: NotRequired[Rss]
    modified_rss: NotRequired[ModifiedRss]
    statistical: NotRequired[Statistical]
    contributors: list[Contributor]
    correlations: NotRequired[list[CorrelatedPair]]
    errors: NotRequired[Texts]
    warnings: NotRequired[Texts]
    #: what the reader assumed (the table found, the columns read, units, rows skipped)
    reading_notes: NotRequired[Texts]
    shift_sides: NotRequired[dict[str, Any]]
    stage2_first_contact: NotRequired[dict[str, Any]]
    allocation: NotRequired[Allocation]
    seed: NotRequired[int | None]
    monte_carlo: NotRequired[MonteCarlo]
    stagger: NotRequired[Stagger]
    exact: NotRequired[Exact]
    submitted_monte_carlo: NotRequired[MonteCarlo]
    submitted_exact: NotRequired[Exact]
    stagger_design: NotRequired[dict[str, Any]]
    rare_yield: NotRequired[RareYield]
    sensitivity: NotRequired[Sensitivity]
    what_if: NotRequired[WhatIf]
    title_block: NotRequired[TitleBlock]
    formula: NotRequired[Formula]
    nonlinear: NotRequired[dict[str, Any]]
    profile: NotRequired[Profile]
    # the measured parts; the report also reads them as a batch entry holds them (a list of
    # rows, the target beside it)
    measured: NotRequired[Measured | list[MeasuredRow]]
    cpk_target: NotRequired[Number]
    as_measured: NotRequired[AsMeasured]
    # a run of a batch (tolalloc.batch): the input's record, a supplier build, the workbook
    batch: NotRequired[dict[str, Any]]
    build: NotRequired[dict[str, Any]]
    output: NotRequired[str | None]
    #: several outputs of shared rows (an Outputs sheet): the document is the worst output's
    outputs: NotRequired[Outputs]


@open_section
class BatchEntry(_Yield, total=False):
    """One input of a batch document (the columns of the summary and, where the batch ran
    in this process or names it, the input's own run document)."""

    path: str
    name: str | None
    kind: str | None
    status: str | None
    supplier: str | None
    model: str | None
    unit: str | None
    limits: Limits | None
    nominal: Number
    worst_case: Range | None
    rss: Rss | None
    mean: Number
    std: Number
    yield_ci95: Pair | None
    below_lower: Share
    above_upper: Share
    samples: int | None
    bands: str | None
    exact_yield: Share
    verdict: Verdict | None
    as_measured: dict[str, Any] | None
    measured: list[MeasuredRow]
    files: list[FileRecord]
    warnings: int | Texts | None
    json: str | None
    output: str | None
    document: RunDocument | None


@open_section
class BatchDocument(TypedDict):
    """The ``tolalloc batch --json`` document and ``summary.json``."""

    tool: NotRequired[Tool]
    document_version: NotRequired[int]
    files: list[BatchEntry]


# ---------------------------------------------------------------------------------------------
# the JSON Schema generated from the sections
# ---------------------------------------------------------------------------------------------

_SCALARS = {str: {"type": "string", "maxLength": MAX_TEXT}, bool: {"type": "boolean"},
            int: {"type": "integer"}, float: {"type": "number"},
            type(None): {"type": "null"}}


def _schema_of(hint, definitions: dict) -> dict:
    origin = typing.get_origin(hint)
    if origin is Annotated:
        inner, *marks = typing.get_args(hint)
        schema = dict(_schema_of(inner, definitions))
        for mark in marks:
            if isinstance(mark, Bounds):
                schema.update(minimum=mark.low, **{"x-what": mark.what})
                if mark.high is not None:
                    schema["maximum"] = mark.high
            if isinstance(mark, Items):
                schema.update(maxItems=mark.most, **{"x-items-name": mark.what})
                if mark.least:
                    schema["minItems"] = mark.least
        return schema
    if origin in (Union, types.UnionType):
        options = [_schema_of(a, definitions) for a in typing.get_args(hint)]
        simple = [o["type"] for o in options if set(o) == {"type"}]
        if len(simple) == len(options):  # number | integer | null -> one type list
            return {"type": [t for t in simple if t != "integer" or "number" not in simple]}
        return {"anyOf": options}
    if origin is list:
        (item,) = typing.get_args(hint)
        return {"type": "array", "maxItems": MAX_ITEMS, "items": _schema_of(item, definitions)}
    if origin is dict:
        _, value = typing.get_args(hint)
        return {"type": "object", "additionalProperties": _schema_of(value, definitions)}
    if hint is Any:
        return {}
    if hint in _SCALARS:
        return dict(_SCALARS[hint])
    if typing.is_typeddict(hint):
        name = hint.__name__
        if name not in definitions:
            definitions[name] = {}  # a placeholder against recursion
            hints = typing.get_type_hints(hint, include_extras=True)
            hints.update({k: v for k, v in hint.__annotations__.items() if k not in hints})
            properties = {}
            for key, value in hints.items():
                if typing.get_origin(value) in (NotRequired, typing.Required):
                    value = typing.get_args(value)[0]
                properties[key] = _schema_of(value, definitions)
            definitions[name] = {
                "type": "object", "properties": properties,
                "required": sorted(k for k in hints if k not in hint.__optional_keys__),
                "additionalProperties": hint in _OPEN}
        return {"$ref": f"#/$defs/{name}"}
    raise TypeError(f"no JSON Schema for {hint!r}")


def json_schema(section=RunDocument) -> dict:
    """The JSON Schema (2020-12) of a document: :class:`RunDocument` or
    :class:`BatchDocument`."""
    definitions: dict = {}
    root = _schema_of(section, definitions)
    name = root["$ref"].rsplit("/", 1)[1]
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "$id": f"https://tolalloc.invalid/schema/{name}-v{DOCUMENT_VERSION}.json",
            "title": f"tolalloc {name}, document_version {DOCUMENT_VERSION}",
            **definitions[name], "$defs": definitions}


# ---------------------------------------------------------------------------------------------
# checking a document read back
# ---------------------------------------------------------------------------------------------

_JSON_TYPES = {"string": "a text", "integer": "an integer", "number": "a number",
               "boolean": "true or false", "null": "null", "array": "a list",
               "object": "an object"}


def _json_type(value) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list):
        return "array"
    if isinstance(value, dict):
        return "object"
    return type(value).__name__


def _fits(value, types_: list[str]) -> bool:
    kind = _json_type(value)
    return kind in types_ or (kind == "integer" and "number" in types_)


class _Checker:
    def __init__(self, schema: dict):
        self.definitions = schema["$defs"]
        self.problems: list[str] = []

    def say(self, path: str, text: str) -> None:
        if len(self.problems) < MAX_PROBLEMS:
            self.problems.append(f"{path or '(the document)'}: {text}")

    def resolve(self, schema: dict) -> dict:
        while "$ref" in schema:
            schema = self.definitions[schema["$ref"].rsplit("/", 1)[1]]
        return schema

    def visit(self, value, schema: dict, path: str, depth: int) -> None:
        if len(self.problems) >= MAX_PROBLEMS:
            return
        if depth > MAX_DEPTH:
            self.say(path, f"nested deeper than {MAX_DEPTH} levels")
            return
        schema = self.resolve(schema)
        if "anyOf" in schema:
            options = [self.resolve(o) for o in schema["anyOf"]]
            for option in options:
                if _fits(value, _as_list(option.get("type"))) or not option.get("type"):
                    self.visit(value, option, path, depth)
                    return
            expected = " or ".join(_JSON_TYPES[t] for o in options
                                   for t in _as_list(o.get("type")))
            self.say(path, f"expected {expected}, found {_describe(value)}")
            return
        if isinstance(value, float) and not math.isfinite(value):
            self.say(path, f"expected a finite number, found {value!r} (tolalloc writes a "
                           "value it could not compute as null)")
            return
        expected = _as_list(schema.get("type"))
        if expected and not _fits(value, expected):
            self.say(path, f"expected {' or '.join(_JSON_TYPES[t] for t in expected)}, "
                           f"found {_describe(value)}")
            return
        if isinstance(value, (int, float)) and not isinstance(value, bool) and (
                "minimum" in schema or "maximum" in schema):
            low, high = schema.get("minimum", -math.inf), schema.get("maximum", math.inf)
            slack = 1e-9 if schema.get("x-what") == "a share" else 0.0  # to its rounding
            if not low - slack <= value <= high + slack:
                what = f" ({schema['x-what']})" if schema.get("x-what") else ""
                wanted = (f"from {low:g} to {high:g}" if math.isfinite(high)
                          else f"of at least {low:g}")
                self.say(path, f"expected a number {wanted}{what}, found {_describe(value)}")
        elif isinstance(value, str):
            if len(value) > schema.get("maxLength", MAX_TEXT):
                self.say(path, f"expected at most {schema.get('maxLength', MAX_TEXT):,} "
                               f"characters, found {len(value):,}")
        elif isinstance(value, list):
            most, least = schema.get("maxItems", MAX_ITEMS), schema.get("minItems", 0)
            what = schema.get("x-items-name", "items")
            if len(value) > most:
                self.say(path, f"expected at most {most:,} {what}, found {len(value):,}")
                return
            if len(value) < least:
                self.say(path, f"expected at least {least:,} {what}, found {len(value):,}")
            items = schema.get("items", {})
            for i, item in enumerate(value):
                self.visit(item, items, f"{path}.{i}" if path else str(i), depth + 1)
        elif isinstance(value, dict):
            properties = schema.get("properties", {})
            for key in schema.get("required", ()):
                if key not in value:
                    self.say(path, f"the key '{key}' is missing")
            extra = schema.get("additionalProperties", True)
            for key, item in value.items():
                where = f"{path}.{key}" if path else str(key)
                if len(key) > MAX_TEXT:
                    self.say(path, f"a key of {len(key):,} characters (at most {MAX_TEXT:,})")
                elif key in properties:
                    self.visit(item, properties[key], where, depth + 1)
                elif extra is False:
                    self.say(where, "not a key of this document (a newer tolalloc's, or a "
                                    "misspelling)")
                else:
                    self.visit(item, extra if isinstance(extra, dict) else {}, where, depth + 1)


def _as_list(kind) -> list[str]:
    if kind is None:
        return []
    return [kind] if isinstance(kind, str) else list(kind)


def _describe(value) -> str:
    kind = _JSON_TYPES.get(_json_type(value), type(value).__name__)
    if isinstance(value, (bool, int, float)) or value is None:
        return f"{kind} ({value!r})" if value is not None else kind
    if isinstance(value, str):
        shown = value if len(value) <= 40 else value[:37] + "..."
        return f"{kind} ({shown!r})"
    return f"{kind} of {len(value):,} {'keys' if isinstance(value, dict) else 'items'}"


def problems(document, section=RunDocument) -> list[str]:
    """What in ``document`` does not fit the schema of ``section`` (at most
    :data:`MAX_PROBLEMS`, each with its JSON path); empty where it fits."""
    schema = json_schema(section)
    checker = _Checker(schema)
    checker.visit(document, schema, "", 0)
    return checker.problems


def defines(path: str, section=RunDocument) -> bool:
    """Whether the dotted ``path`` (``monte_carlo.yield_ci95.0``, as the report view names
    a number) is a key of ``section``'s documents: listed, under a map, or inside an open
    section."""
    schema = json_schema(section)
    checker = _Checker(schema)
    node = schema
    for part in path.split("."):
        node = checker.resolve(node)
        if "anyOf" in node:  # X | null: the non-null option
            node = next(o for o in map(checker.resolve, node["anyOf"]) if o.get("type") != "null")
        kinds = _as_list(node.get("type"))
        if "array" in kinds and part.isdigit():
            node = node.get("items", {})
        elif "object" in kinds and part in node.get("properties", {}):
            node = node["properties"][part]
        elif "object" in kinds and isinstance(node.get("additionalProperties"), dict):
            node = node["additionalProperties"]
        else:
            return "object" in kinds and node.get("additionalProperties") is True or node == {}
    return True


def version_of(document: dict) -> int:
    """The document's ``document_version`` (0 where it has none); a ValueError where it is
    not a whole number or is newer than this tolalloc's :data:`DOCUMENT_VERSION`."""
    version = document.get("document_version", 0)
    if isinstance(version, bool) or not isinstance(version, int):
        raise ValueError(f"document_version: expected a whole number, found "
                         f"{_describe(version)}")
    if version > DOCUMENT_VERSION:
        written = ((document.get("tool") or {}).get("version")
                   if isinstance(document.get("tool"), dict) else None)
        raise ValueError(f"document_version {version} was written by a newer tolalloc"
                         f"{f' ({written})' if isinstance(written, str) else ''}; this "
                         f"tolalloc reads document versions up to {DOCUMENT_VERSION}. "
                         "Upgrade tolalloc (pip install -U tolalloc) to read it.")
    if version < 0:
        raise ValueError(f"document_version: expected 0 to {DOCUMENT_VERSION}, found {version}")
    return version


def upgrade(document: dict) -> dict:
    """A run document of an older version in this version's layout (a new dict; version 0:
    the warnings that start with :data:`LEGACY_ERROR_PREFIX` become ``errors``)."""
    if version_of(document) == DOCUMENT_VERSION:
        return document
    upgraded = dict(document)
    said = document.get("warnings")
    if isinstance(said, list) and "errors" not in document:
        legacy = [w for w in said if isinstance(w, str) and w.startswith(LEGACY_ERROR_PREFIX)]
        upgraded["errors"] = [w[len(LEGACY_ERROR_PREFIX):] for w in legacy]
        upgraded["warnings"] = [w for w in said if w not in legacy]
    upgraded["document_version"] = DOCUMENT_VERSION
    return upgraded
