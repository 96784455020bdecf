"""Typed inputs: the settings and contributors of one workbook, and the stack they define."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import rv
from .correlation import CorrelationPair, correlation_matrix
from .errors import InputError
from .outputs import Output
from .schema import (CONTRIBUTORS_SHEET, CORRELATION_SHEET, GROUP_HEADER, OUTPUT_STAGE_HEADER,
                     OUTPUT_STAGE_TOTAL, OUTPUTS_SHEET)
from .stack import Contributor, Stack, stage_rows, stage_stack

RV_STAGE_KEYS = ("stage1", "stage2", "stage3")


@dataclass(frozen=True)
class Settings:
    """Every ``Settings`` key, typed, with defaults applied (see :mod:`tolalloc.schema`).

    Limits are in the output unit (arcmin for rv-reducer); modifications in mm; the
    stagger angle and preload in arcmin. ``geometry`` holds the raw geometry values for
    :meth:`RVGeometry.create`; ``cells`` maps a key to its ``Settings!B5`` cell.
    """

    model: str
    upper_limit: float
    lower_limit: float
    output_unit: str
    geometry: dict[str, float] = field(default_factory=dict)
    equidistant_modification: float = 0.0
    shift_modification: float = 0.0
    kn: float = 0.0
    stagger_angle: float = 0.0
    max_preload: float | None = None
    stagger_fraction: float | None = None
    method: str = "none"
    criterion: str = "worst-case"
    yield_target: float = 0.9973
    #: the yield every output of an Outputs sheet must reach at once (None: none)
    joint_yield_target: float | None = None
    optimise_profile: bool = False
    profile_target: float = 0.01
    profile_points: int = 181
    min_modification_backlash: float = 0.0
    yield_method: str = "monte-carlo"
    samples: int = 100_000
    seed: int | None = None
    max_seconds: float = 300.0
    rare_yield: bool = False
    sobol: bool = False
    output_formula: str | None = None
    output_cell: str | None = None
    group_correlation: float | None = None
    #: the report's title block: schema.TITLE_BLOCK_KEYS -> text as written (absent: blank)
    title_block: dict[str, str] = field(default_factory=dict)
    cells: dict[str, str] = field(default_factory=dict, compare=False)

    @property
    def is_formula(self) -> bool:
        return self.model == "formula"

    @property
    def is_rv(self) -> bool:
        return self.model == "rv-reducer"

    @property
    def joint_stagger(self) -> dict:
        """The joint Monte Carlo's staggered assembly (tolalloc.outputs.joint_yield's
        stagger_angle and max_preload): the RV model's, none for the others."""
        return (dict(stagger_angle=self.stagger_angle, max_preload=self.max_preload)
                if self.is_rv else {})


@dataclass(frozen=True)
class TableInfo:
    """Where the contributors table is: sheet, last header row, column number per field."""

    sheet: str
    header_row: int
    columns: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class OutputSpec:
    """One row of the ``Outputs`` sheet: an output of the shared rows (tolalloc.outputs).

    name : as written;  lower_limit, upper_limit : [unit] (+-inf for an open side);
    yield_target : [1];  unit : the output's unit
    sensitivities : one per contributor (stack order), its ``Sensitivity[NAME]`` cell
        [unit / mm], as a Sensitivity (0 where the output does not use the row)
    cells : field -> its cell (``Outputs!B3``), for messages
    formula : the formula model's output compiled (tolalloc.formula.CompiledFormula; its
        ``Formula`` cell), None for the linear model; its sensitivities are then its gradient
        at the nominal
    stage : the rv-reducer model's output: the stage it is (RV_STAGE_KEYS) or 'total' (its
        ``Stage`` cell); None for the other models. Its sensitivities are the model's
        (:func:`shared_outputs`), none from the sheet
    """

    name: str
    lower_limit: float
    upper_limit: float
    yield_target: float
    unit: str
    sensitivities: tuple[float, ...]
    cells: dict[str, str] = field(default_factory=dict, compare=False)
    formula: object = field(default=None, compare=False)
    stage: str | None = None


@dataclass(frozen=True)
class Project:
    """One workbook's inputs: settings, contributors and, optionally, a profile target.

    warnings : readings that may be wrong, said on stderr, in the JSON and on the Summary
    notes : what the reader assumed (the table it found, the column mapping, units, rows
        skipped), printed by ``tolalloc check``
    """

    settings: Settings
    contributors: tuple[Contributor, ...]
    path: Path | None = None
    profile_target: tuple[tuple[float, float], ...] | None = None  # (phi [deg], target [mm])
    warnings: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    table: TableInfo | None = None
    #: SHA-256 of the input file as it was read (traceability in reports)
    input_sha256: str | None = None
    #: the formula model's output compiled to numpy (tolalloc.formula.CompiledFormula)
    formula: object = None
    #: the saved results of the formula cells of the sheets the reader parsed, and those
    #: sheets' titles: the results copy carries them without reading the sheets again
    cached_values: dict = field(default_factory=dict, compare=False, repr=False)
    parsed_sheets: tuple[str, ...] = ()
    #: the Correlation sheet's pairs (tolalloc.correlation.CorrelationPair)
    correlations: tuple[CorrelationPair, ...] = ()
    #: the Outputs sheet's outputs; empty: one output, the Settings' window
    outputs: tuple[OutputSpec, ...] = ()
    #: one RV output's project (:func:`output_project`): the stage (RV_STAGE_KEYS) whose stack
    #: alone it is (tolalloc.stack.stage_stack); None: the whole reducer
    stage: str | None = None

    def geometry(self) -> rv.RVGeometry:
        """The RV geometry, derived and checked (raises GeometryError with cells)."""
        return rv.RVGeometry.create(**self.settings.geometry, where=self.settings.cells)


def formula_stack(formula, rows, unit: str, point=None) -> Stack:
    """The formula model as a :class:`Stack`: linearised at ``point`` (default the nominal:
    each row's sensitivity is the formula's derivative there; tolalloc.nonlinear.linear_stack)
    with the formula itself attached, so the Monte Carlo evaluates the true output."""
    import dataclasses

    from .nonlinear import linear_stack

    return dataclasses.replace(linear_stack(formula, rows, unit, point),
                               function=formula.evaluate_columns)


def build_stack(project: Project) -> Stack:
    """The project's stack (:func:`model_stack`) with its rows' correlations attached
    (tolalloc.correlation: the Correlation sheet and the Correlation groups, checked).

    Refused, with the reason: correlations in a formula model (its statistics are taken for
    independent rows) and on a row of the RV model's stage-1 root term (whose exact mean
    and variance assume independent rows). One RV stage's project (``project.stage``) is
    that stage's stack alone (tolalloc.stack.stage_stack)."""
    stack = _correlated_stack(project)
    return stack if project.stage is None else stage_stack(stack, project.stage)


def _correlated_stack(project: Project) -> Stack:
    import dataclasses

    stack = model_stack(project)
    settings = project.settings
    groups = [c.group for c in stack.contributors]
    matrix = correlation_matrix(stack.ids, project.correlations, groups,
                                settings.group_correlation,
                                settings.cells.get("group_correlation", "Settings"))
    if matrix is None:
        return stack
    coupled = np.any(matrix - np.eye(len(matrix)) != 0, axis=1)
    if settings.is_formula:
        raise InputError([f"{CORRELATION_SHEET}: correlated rows are read for the linear and "
                          "rv-reducer models; a formula model's statistics take its rows as "
                          f"independent: remove the {CORRELATION_SHEET} sheet and the "
                          f"{GROUP_HEADER} column, or model the output as a linear stack"])
    root = [stack.contributors[j] for j in stack.root_rows if coupled[j]]
    if root:
        raise InputError([f"{CONTRIBUTORS_SHEET}!A{c.row}: '{c.id}' is correlated but is in "
                          "stage 1's root term (its sensitivity comes from the RV model), "
                          "whose statistics take its rows as independent; remove its "
                          "correlations or give the row a Sensitivity" for c in root])
    return dataclasses.replace(stack, correlation=matrix)


def model_stack(project: Project) -> Stack:
    """Resolve every sensitivity and the model's own terms into one :class:`Stack`.

    Linear model: one stage, sensitivities from the rows. RV model (docs/model.md 2-4):
    blank sensitivities of known IDs come from :func:`rv.linear_sensitivities` (stage 2's at
    the contact that binds for the sheet's modification); known stage-1
    pitch/helix/parallelism rows without a user sensitivity form the root term Jn; the
    modification backlash dphi2_mod is stage 2's own nominal.
    """
    settings = project.settings
    rows = project.contributors
    if settings.is_formula:
        return formula_stack(project.formula, rows, settings.output_unit)
    if not settings.is_rv:
        sensitivities = np.array([c.sensitivity for c in rows], dtype=float)
        return Stack(rows, sensitivities, ("total",) * len(rows), ("total",), {},
                     settings.output_unit)
    geometry = project.geometry()
    linear = rv.linear_sensitivities(geometry, settings.kn, settings.equidistant_modification,
                                     settings.shift_modification)
    root_ids = {c.model_id for c in rows
                if c.sensitivity is None and c.model_id
                and rv.KNOWN_BY_ID[c.model_id].term == "root"}
    weights = rv.root_weights(geometry, root_ids)
    sensitivities = np.zeros(len(rows))
    root = np.zeros(len(rows))
    problems = []
    for j, c in enumerate(rows):
        if c.sensitivity is not None:
            sensitivities[j] = c.sensitivity
        elif c.model_id in weights:
            root[j] = weights[c.model_id]
        elif c.model_id in linear:
            sensitivities[j] = linear[c.model_id]
        else:  # the reader guarantees this cannot happen; keep the message honest anyway
            problems.append(f"{CONTRIBUTORS_SHEET}!A{c.row}: '{c.id}' needs a Sensitivity.")
    if problems:
        raise InputError(problems)
    row_stages = tuple(f"stage{c.stage}" for c in rows)
    base = {"stage2": float(rv.modification_backlash(
        geometry, settings.equidistant_modification, settings.shift_modification))}
    return Stack(rows, sensitivities, row_stages, RV_STAGE_KEYS, base, "arcmin",
                 root_weights=root if root.any() else None,
                 root_scale=-rv.stage1_scale(geometry), root_stage="stage1")



def stage2_error_ranges(stack: Stack) -> dict[str, tuple[float, float]]:
    """(min, max) over the bands of each stage-2 aggregate  [mm] (:func:`rv.stage2_aggregates`).

    Only rows whose sensitivity the model supplies (a known stage-2 ID, no user Sensitivity)
    take part: a user's sensitivity makes the row linear by the user's word. A row's actual
    value is its nominal plus its band.
    """
    ranges = {kind: (0.0, 0.0) for kind in ("equidistant", "shift", "tangential", "eccentricity")}
    for c in stack.contributors:
        if c.sensitivity is not None or c.model_id not in rv.STAGE2_ERROR_KINDS:
            continue
        kind, weight = rv.STAGE2_ERROR_KINDS[c.model_id]
        ends = sorted((weight * (c.nominal + c.lower), weight * (c.nominal + c.upper)))
        low, high = ranges[kind]
        ranges[kind] = (low + ends[0], high + ends[1])
    return ranges


def output_project(project: Project, spec: OutputSpec) -> Project:
    """The single-output project of one output: the Settings' window, yield target and unit
    replaced by the output's, every row's Sensitivity by its ``Sensitivity[NAME]``, so that
    each output is exactly the workbook the engineer would have written for it alone.

    An RV output: 'total' is the workbook itself with the output's window; a stage is that
    stage's stack alone (``Project.stage``), run without what belongs to the assembled
    reducer (the staggered assembly of stagger_angle, max_preload and stagger_fraction, and
    the profile optimiser), each said in its warnings (:func:`stage_output_notes`)."""
    import dataclasses

    settings = dataclasses.replace(project.settings, lower_limit=spec.lower_limit,
                                   upper_limit=spec.upper_limit, yield_target=spec.yield_target,
                                   output_unit=spec.unit)
    if spec.formula is not None:  # a formula model: the output's own formula
        return dataclasses.replace(project, settings=settings, formula=spec.formula, outputs=())
    if spec.stage == "total":
        return dataclasses.replace(project, settings=settings, outputs=())
    if spec.stage is not None:
        settings = dataclasses.replace(settings, stagger_angle=0.0, max_preload=None,
                                       stagger_fraction=None, optimise_profile=False)
        return dataclasses.replace(project, settings=settings, outputs=(), stage=spec.stage,
                                   warnings=project.warnings + tuple(
                                       stage_output_notes(project, spec)))
    rows = tuple(dataclasses.replace(c, sensitivity=float(a))
                 for c, a in zip(project.contributors, spec.sensitivities))
    return dataclasses.replace(project, settings=settings, contributors=rows, outputs=())


def stage_output_notes(project: Project, spec: OutputSpec) -> list[str]:
    """What one RV stage output leaves out: the other stages' rows, and the Settings that
    belong to the assembled reducer (:func:`output_project`)."""
    settings = project.settings
    number = spec.stage.removeprefix("stage")
    inside = sum(1 for c in project.contributors if c.stage == number)
    notes = [f"the output '{spec.name}' is stage {number} of the reducer alone: its {inside} "
             f"row{'s' if inside != 1 else ''}; the other stages' "
             f"{len(project.contributors) - inside} rows do not enter it"]
    left = [key for key, on in (("stagger_angle", settings.stagger_angle > 0),
                                ("max_preload", settings.max_preload is not None),
                                ("stagger_fraction", settings.stagger_fraction is not None))
            if on]
    if left:
        notes.append(f"the output '{spec.name}' is unstaggered: {', '.join(left)} (the staggered "
                     "assembly of the two cycloid wheels) belong to the assembled reducer, "
                     f"its output of Stage {OUTPUT_STAGE_TOTAL}")
    if settings.optimise_profile:
        notes.append(f"the output '{spec.name}' runs without the profile optimiser "
                     "(optimise_profile): it designs the whole reducer's modification, and is "
                     f"run for its output of Stage {OUTPUT_STAGE_TOTAL}")
    return notes


def shared_outputs(project: Project) -> tuple[Stack, tuple[Output, ...]]:
    """The shared stack (the rows, their bands and correlations; tolalloc.outputs) and the
    outputs of a project with an Outputs sheet. A formula model's output is its formula,
    with its gradient at the nominal as its sensitivities (tolalloc.nonlinear.linear_stack).
    An rv-reducer model's output is a stage of the model's own stack or its total
    (``Output.stage``): its sensitivities are the model's over that stage's rows (0
    elsewhere), its offset the stage's base."""
    if not project.outputs:
        raise InputError([f"{OUTPUTS_SHEET}: no outputs; a workbook without an {OUTPUTS_SHEET} "
                          "sheet is one output (the Settings' window)"])
    if project.settings.is_rv:
        return _rv_outputs(project)
    if any((spec.formula is None) == project.settings.is_formula for spec in project.outputs):
        raise InputError([f"{OUTPUTS_SHEET}: a formula model needs a compiled formula for "
                          "every output, a linear model none"])
    stack = build_stack(output_project(project, project.outputs[0]))
    outputs = []
    for spec in project.outputs:
        if spec.formula is None:
            outputs.append(Output(spec.name, np.array(spec.sensitivities, dtype=float), 0.0,
                                  spec.lower_limit, spec.upper_limit, spec.yield_target,
                                  spec.unit))
            continue
        linear = formula_stack(spec.formula, project.contributors, spec.unit)
        outputs.append(Output(spec.name, linear.sensitivities, linear.base["total"],
                              spec.lower_limit, spec.upper_limit, spec.yield_target, spec.unit,
                              spec.formula))
    return stack, tuple(outputs)


def _rv_outputs(project: Project) -> tuple[Stack, tuple[Output, ...]]:
    """shared_outputs of the rv-reducer model: the workbook's own stack, one output a stage."""
    missing = [spec.name for spec in project.outputs if spec.stage is None]
    if missing:
        raise InputError([f"{OUTPUTS_SHEET}: the rv-reducer model's outputs need a "
                          f"{OUTPUT_STAGE_HEADER} each; {', '.join(missing)} "
                          f"{'have' if len(missing) > 1 else 'has'} none"])
    stack = build_stack(project)
    outputs = []
    for spec in project.outputs:
        rows = stage_rows(stack, spec.stage)
        sensitivities = np.zeros(len(stack.contributors))
        sensitivities[rows] = stack.sensitivities[rows]
        offset = (sum(stack.base.values()) if spec.stage == "total"
                  else stack.base.get(spec.stage, 0.0))
        outputs.append(Output(spec.name, sensitivities, float(offset), spec.lower_limit,
                              spec.upper_limit, spec.yield_target, spec.unit, stage=spec.stage))
    return stack, tuple(outputs)
