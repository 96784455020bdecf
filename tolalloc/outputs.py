"""Several outputs of one set of contributors: each output its own sensitivities,
constant and window; the joint yield that every output is inside its window at once.

K outputs over n shared rows (``Output``; the shared stack carries the rows, their bands,
laws and correlations): a linear system Y_k = offset_k + sum_j a_kj (nominal_j + x_j), a
formula model's formulas (``Output.formula``, linearised in ``sensitivities``) or the stages
and total of the rv-reducer model (``Output.stage``). Each output alone is an ordinary
single-output stack (:func:`output_stack`; an RV output :func:`tolalloc.stack.stage_stack`),
so everything a single output has (statistics, Monte Carlo, exact, allocation) applies to it
unchanged.

The joint yield P(L_k <= Y_k <= U_k for every k):

* :func:`joint_yield`: a Monte Carlo over the shared rows, every output from the same draw
  (the rows sampled once by :class:`tolalloc.distributions.RowSampler`, its Gaussian copula
  for correlated rows), with its confidence interval (:data:`tolalloc.intervals.INTERVALS`)
  and each output's own failure count, so that the output that fails most often is named.
* RV outputs (``Output.stage``): each output one stage of the rv-reducer model's staged
  stack, or its total; the joint Monte Carlo evaluates every stage and the total on the same
  draw, each output as :func:`tolalloc.stack.stage_stack` of its stage, the one stack its
  own single-output run is (tolalloc.project.output_project), stage 1's root term included.
  With a stagger angle the total is counted as its own run's staggered Monte Carlo counts it
  (tolalloc.rv.stagger_correction: stage 2 at max(dphi2 - 4 delta', 0), and inside only
  with the preload within max_preload); the stages stay unstaggered, as their own runs are.
  No exact joint yield: the root term is not linear.
* :func:`joint_yield_normal`: exact when every row is normal: Y is multivariate normal with
  mean offset + A mu and covariance A D R D A^T (D = diag(sigma_j), R the rows' correlation),
  and the yield is its probability over the window box, ``scipy.stats.multivariate_normal.cdf``
  with ``lower_limit`` (Genz's quasi-Monte Carlo integration, absolute error about 1e-5 by
  default: :data:`NORMAL_ABSEPS` asks for less).

A row whose Cp / Cpk mean shift has no given direction shifts toward the side that raises
*each* output in the single-output numbers (tolalloc.stack.row_directions), which is not one
physical part when two outputs see it with opposite signs; the joint numbers take the side of
the first output that uses the row (RV outputs: the staged stack's own, a row being in one
stage), and :func:`shift_conflicts` names such rows (a warning).
"""
from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .distributions import RowSampler, contributor_sampling, normal_cdf
from .errors import InputError, TimeLimitError
from .intervals import INTERVALS
from .rv import stagger_correction
from .stack import Stack, row_directions, row_moments, unknown_shift_rows

#: samples per block of the joint Monte Carlo, at most; and its most values (rows x samples)
#: a block, so that the float64 block stays at 32 MB whatever the rows
JOINT_BLOCK = 65_536
JOINT_BLOCK_VALUES = 4_194_304
#: the absolute error asked of scipy's multivariate normal cdf
NORMAL_ABSEPS = 1e-7
#: its evaluations per output (scipy's default is 1,000,000 per dimension)
NORMAL_MAXPTS = 1_000_000


@dataclass(frozen=True)
class Output:
    """One output of a multi-output system.

    name : str
    sensitivities : ndarray (n,)  a_kj  [output unit / mm] over the shared stack's rows
    offset : float  [output unit]   Y_k at every row's value zero
    lower_limit, upper_limit : float  [output unit]  the window (+-inf for an open side)
    yield_target : float  [1]
    unit : str  the output's unit
    formula : a formula model's output (tolalloc.formula.CompiledFormula), None for a linear
        one; then ``sensitivities`` and ``offset`` are its linearisation at the nominal and
        the joint Monte Carlo evaluates the formula itself
    stage : an rv-reducer output: the shared staged stack's stage it is ('stage1', ...) or
        'total'; ``sensitivities`` are then that stage's rows' linear ones (0 elsewhere, the
        root term's rows too) and ``offset`` its base, and the joint Monte Carlo evaluates
        the stage itself (:func:`tolalloc.stack.stage_stack`)
    """

    name: str
    sensitivities: np.ndarray
    offset: float
    lower_limit: float
    upper_limit: float
    yield_target: float = 0.9973
    unit: str = "mm"
    formula: object = None
    stage: str | None = None


#: what each use of :func:`check_linear` takes besides linear outputs (formula outputs, RV
#: stage outputs) and its refusal of the others
USES = {
    "exact": (False, False, "the exact joint yield needs linear outputs (sensitivities per "
              "row, no stages, no root term, no formula model); formula and rv-reducer outputs "
              "have the Monte Carlo joint yield"),
    "monte-carlo": (True, True, "the outputs must all be linear, all formulas of a formula "
                    "model or all stages (or the total) of an rv-reducer model, not a mix"),
    "allocation": (False, True, "the joint allocation takes linear or rv-reducer outputs; "
                   "formula outputs are allocated jointly by "
                   "tolalloc.formula_model.allocate_outputs")}


def check_linear(stack: Stack, outputs: Sequence[Output], use: str = "exact") -> None:
    """InputError unless the outputs are what ``use`` (:data:`USES`) takes: linear outputs
    of a linear stack (no root term, no formula, no stages), and for the Monte Carlo formula
    outputs (every one a formula, the stack a formula model's), for the Monte Carlo and the
    allocation RV outputs (every one a stage of the staged stack or its total); and every
    output has one sensitivity per row and a window."""
    formulas, stages, refusal = USES[use]
    problems = []
    with_formula = [o.formula is not None for o in outputs]
    with_stage = [o.stage is not None for o in outputs]
    formula_outputs = formulas and stack.function is not None and all(with_formula)
    stage_outputs = (stages and stack.has_stages and stack.function is None
                     and all(with_stage) and not any(with_formula))
    if not (formula_outputs or stage_outputs) and (
            stack.root_rows.size or stack.function is not None or stack.has_stages
            or any(with_formula) or any(with_stage)):
        problems.append(refusal)
    if stage_outputs:
        problems += [f"output {o.name}: no stage {o.stage} in the stack (stages "
                     f"{', '.join(stack.stages)} and total)" for o in outputs
                     if o.stage != "total" and o.stage not in stack.stages]
    if not outputs:
        problems.append("no output given")
    names = [o.name.casefold() for o in outputs]
    for o in outputs:
        if np.shape(o.sensitivities) != (len(stack.contributors),):
            problems.append(f"output {o.name}: {np.size(o.sensitivities)} sensitivities for "
                            f"{len(stack.contributors)} rows")
        if math.isnan(o.lower_limit) or math.isnan(o.upper_limit) or o.lower_limit > o.upper_limit:
            problems.append(f"output {o.name}: the window [{o.lower_limit:g}, {o.upper_limit:g}] "
                            "is not an interval")
        if names.count(o.name.casefold()) > 1:
            problems.append(f"output {o.name}: the name is given twice")
    if problems:
        raise InputError(sorted(set(problems), key=problems.index))


def output_stack(stack: Stack, output: Output) -> Stack:
    """The single-output stack of one output: the shared rows with its sensitivities and offset."""
    function = None if output.formula is None else output.formula.evaluate_columns
    return dataclasses.replace(stack, sensitivities=np.asarray(output.sensitivities, dtype=float),
                               base={"total": float(output.offset)}, unit=output.unit,
                               function=function)


def shared_directions(stack: Stack, outputs: Sequence[Output]) -> np.ndarray:
    """Each row's mean-shift side for the joint numbers: that of the first output using it
    (RV outputs: the staged stack's own, which each stage's stack shares: a row is in one
    stage, and its side depends on it alone)."""
    if all(o.stage is not None for o in outputs) and stack.has_stages:
        return row_directions(stack)
    direction = np.ones(len(stack.contributors))
    decided = np.zeros(len(stack.contributors), dtype=bool)
    for o in outputs:
        own = row_directions(output_stack(stack, o))
        use = ~decided & (np.asarray(o.sensitivities) != 0)
        direction[use] = own[use]
        decided |= use
    return direction


def shift_conflicts(stack: Stack, outputs: Sequence[Output]) -> list[str]:
    """IDs of the rows whose unknown mean-shift side differs between the outputs using them."""
    unknown = set(unknown_shift_rows(stack))
    sides = [np.sign(np.asarray(o.sensitivities, dtype=float)) for o in outputs]
    found = []
    for j, c in enumerate(stack.contributors):
        used = {float(s[j]) for s in sides if s[j] != 0}
        if c.id in unknown and len(used) > 1:
            found.append(c.id)
    return found


@dataclass(frozen=True)
class JointYield:
    """The joint yield of several outputs.

    method : 'monte-carlo' or 'normal-exact'
    yield_ : float  [1]  P(every output inside its window)
    interval : (low, high) | None   its confidence interval (Monte Carlo)
    samples : int  (0 for the exact method)
    failures : dict name -> fraction of the samples outside that output's window (Monte
        Carlo) or 1 - P(that output inside) (exact)
    worst : str | None  the output that fails most often (None: no output ever fails)
    confidence : float  the interval's confidence (Monte Carlo)
    """

    method: str
    yield_: float
    interval: tuple[float, float] | None
    samples: int
    failures: dict
    worst: str | None
    confidence: float | None = None

    def to_dict(self) -> dict:
        """The ``outputs.joint`` object of the run document (tolalloc.document.JointYield)."""
        return {"method": self.method, "yield": float(self.yield_),
                "interval": None if self.interval is None else [float(v) for v in self.interval],
                "samples": int(self.samples),
                "failures": {k: float(v) for k, v in self.failures.items()}, "worst": self.worst,
                "confidence": self.confidence}


def _matrix(stack: Stack, outputs: Sequence[Output]) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([np.asarray(o.sensitivities, dtype=float) for o in outputs])
    offsets = np.array([float(o.offset) for o in outputs]) + a @ stack.nominal_vector()
    return a, offsets


def joint_yield(stack: Stack, outputs: Sequence[Output], *, samples: int = 200_000,
                seed: int = 0, interval: str = "clopper-pearson", confidence: float = 0.95,
                deadline: float | None = None, stagger_angle: float = 0.0,
                max_preload: float | None = None) -> JointYield:
    """The Monte Carlo joint yield over the shared rows (module docstring); past ``deadline``
    (time.time()) it stops between blocks with TimeLimitError. Formula outputs are each
    evaluated on the same draw of the rows' values (nominal + deviation); a draw where a
    formula has no value counts outside that output's window. RV outputs are each their
    stage's (or the total's) value of the staged stack on the same draw, the value of the
    stack of their stage (tolalloc.stack.stage_stack); with
    ``stagger_angle`` [arcmin] > 0 an RV total output is the staggered total, inside only with
    the preload within ``max_preload`` [arcmin] (None: no limit; module docstring)."""
    check_linear(stack, outputs, use="monte-carlo")
    formulas = [o.formula for o in outputs if o.formula is not None]
    # an RV output's value: its stage's of the staged stack's evaluation, which every stage
    # and the total come from at once (the values of tolalloc.stack.stage_stack's stacks)
    stages = [o.stage for o in outputs if o.stage is not None]
    staggered = np.array([o.stage == "total" for o in outputs]) & (stagger_angle > 0)
    if staggered.any():
        if "stage2" not in stack.stages:
            raise InputError([f"stagger_angle {stagger_angle:g} needs the rv-reducer model's "
                              "stage 2; set stagger_angle to 0"])
        preload_limit = math.inf if max_preload is None else max_preload
    direction = shared_directions(stack, outputs)
    plans = [contributor_sampling(c, d) for c, d in zip(stack.contributors, direction)]
    sampler = RowSampler(plans, correlation=stack.correlation)
    a, offsets = _matrix(stack, outputs)
    coefficients = a[:, sampler.order] * sampler.slopes
    constants = offsets + a[:, sampler.order] @ sampler.intercepts
    lower = np.array([o.lower_limit for o in outputs])[:, None]
    upper = np.array([o.upper_limit for o in outputs])[:, None]
    generator = np.random.PCG64DXSM(seed)
    inside_all = 0
    outside = np.zeros(len(outputs), dtype=np.int64)
    block_size = max(1024, min(JOINT_BLOCK, JOINT_BLOCK_VALUES // max(sampler.rows, 1)))
    raw = np.empty((sampler.rows, block_size), dtype=np.float32)
    done = 0
    while done < samples:
        if deadline is not None and time.time() > deadline:
            raise TimeLimitError(f"the joint Monte Carlo reached its deadline after {done} of "
                                 f"{samples} samples; lower samples or raise max_seconds")
        size = min(block_size, samples - done)
        block = raw if size == block_size else np.empty((sampler.rows, size), dtype=np.float32)
        sampler.fill(generator, block)
        if formulas or stages:
            x = np.empty((sampler.rows, size))
            x[sampler.order] = (sampler.intercepts[:, None] + sampler.slopes[:, None] * block
                                + stack.nominal_vector()[sampler.order, None])
            with np.errstate(all="ignore"):
                if formulas:
                    values = np.array([f.evaluate_columns(x) for f in formulas])
                else:
                    parts = stack.evaluate(x.T)
                    values = np.array([parts[stage] for stage in stages])
        else:
            values = coefficients @ block.astype(float) + constants[:, None]
        if staggered.any():  # the total with stage 2 staggered, as montecarlo.simulate
            dphi2 = parts["stage2"]
            backlash, preload = stagger_correction(dphi2, stagger_angle)
            values[staggered] += backlash - dphi2
        inside = (values >= lower) & (values <= upper)
        if staggered.any():
            inside[staggered] &= preload <= preload_limit
        outside += size - inside.sum(axis=1)
        inside_all += int(np.count_nonzero(inside.all(axis=0)))
        done += size
    failures = {o.name: int(k) / samples for o, k in zip(outputs, outside)}
    return JointYield("monte-carlo", inside_all / samples,
                      INTERVALS[interval](inside_all, samples, confidence), samples, failures,
                      most_failing(failures), confidence)


@dataclass(frozen=True)
class JointFailureBounds:
    """Bounds on the joint failure rate P(some output outside its window) at ppm level, from
    each output's own rare-event failure rate p_k (tolalloc.rare; its two sides added, being
    disjoint): max_k p_k <= P <= sum_k p_k whatever the outputs share (the union holds each
    event; Boole's inequality), the lower bound reached when one output's failures contain
    the others', the upper when no two fail together. With each output's interval
    [l_k, h_k]: max_k l_k <= P <= min(1, sum_k h_k), holding at once with confidence at
    least 1 - m (1 - c) over the m sampled sides' intervals of confidence c each
    (Bonferroni; an exact side's interval is its grid error, not a sampling interval, and is
    not counted: 1 where every side is exact).

    low, high : float  [1]  the bounds from the estimates
    interval : (low, high)  [1]  the bounds from the intervals
    confidence : float  [1]  at least, of ``interval``
    worst : str | None  the output of the largest p_k (None where every p_k is 0)
    rates : dict name -> p_k  [1]
    """

    low: float
    high: float
    interval: tuple[float, float]
    confidence: float
    worst: str | None
    rates: dict

    def to_dict(self) -> dict:
        """The ``outputs.joint_rare`` object of the run document."""
        return {"failure_low": float(self.low), "failure_high": float(self.high),
                "interval": [float(v) for v in self.interval],
                "confidence": float(self.confidence), "worst": self.worst,
                "rates": {k: float(v) for k, v in self.rates.items()}}


def joint_failure_bounds(rare_yields: dict, side_confidence: float) -> JointFailureBounds:
    """:class:`JointFailureBounds` of the outputs' rare-event yields (name ->
    tolalloc.rare.RareYield), each side's interval of ``side_confidence``."""
    if not rare_yields:
        raise ValueError("no output's rare-event yield to bound the joint failure rate with")
    rates = {name: r.below.estimate + r.above.estimate for name, r in rare_yields.items()}
    lows = [r.below.interval[0] + r.above.interval[0] for r in rare_yields.values()]
    highs = [r.below.interval[1] + r.above.interval[1] for r in rare_yields.values()]
    sampled = sum(side.method != "exact" for r in rare_yields.values()
                  for side in (r.below, r.above))
    return JointFailureBounds(
        max(rates.values()), min(1.0, sum(rates.values())),
        (max(lows), min(1.0, sum(highs))), max(0.0, 1.0 - sampled * (1.0 - side_confidence)),
        most_failing(rates), rates)


def most_failing(failures: dict) -> str | None:
    """The output outside its window most often, None where none is ever outside."""
    return max(failures, key=failures.get) if any(v > 0 for v in failures.values()) else None


def output_covariance(stack: Stack, outputs: Sequence[Output]) -> tuple[np.ndarray, np.ndarray]:
    """(mean vector, covariance matrix) of the outputs from the rows' moments: offset + A mu and
    A D R D A^T (R the identity for independent rows)."""
    check_linear(stack, outputs)
    direction = shared_directions(stack, outputs)
    # the rows' moments with the joint shift sides (row_moments reads a row's own
    # shift_direction first)
    unknown = set(unknown_shift_rows(stack))
    rows = tuple(dataclasses.replace(c, shift_direction=float(d)) if c.id in unknown else c
                 for c, d in zip(stack.contributors, direction))
    mean_x, sigma_x, _ = row_moments(dataclasses.replace(stack, contributors=rows))
    a = np.array([np.asarray(o.sensitivities, dtype=float) for o in outputs])
    offsets = np.array([float(o.offset) for o in outputs])
    correlation = np.eye(len(rows)) if stack.correlation is None else stack.correlation
    scaled = a * sigma_x
    return offsets + a @ mean_x, scaled @ correlation @ scaled.T


def joint_yield_normal(stack: Stack, outputs: Sequence[Output]) -> JointYield:
    """The exact joint yield of normal rows (module docstring); InputError for other laws."""
    others = [c.id for c in stack.contributors
              if c.distribution != "normal" or getattr(c, "law", None) is not None]
    if others:
        raise InputError([f"the exact joint yield needs normal rows; {', '.join(others[:5])}"
                          f"{' and more' if len(others) > 5 else ''} are not normal: use the "
                          "Monte Carlo joint yield"])
    from scipy.stats import multivariate_normal  # here, not at import: keeps start-up scipy-free

    mean, covariance = output_covariance(stack, outputs)
    lower = np.array([o.lower_limit for o in outputs])
    upper = np.array([o.upper_limit for o in outputs])
    sigma = np.sqrt(np.diag(covariance))
    failures = {}
    for o, m, s in zip(outputs, mean, sigma):
        if s > 0:
            inside = normal_cdf((o.upper_limit - m) / s) - normal_cdf((o.lower_limit - m) / s)
        else:
            inside = 1.0 if o.lower_limit <= m <= o.upper_limit else 0.0
        failures[o.name] = 1.0 - inside
    varying = sigma > 0
    if not np.all((lower[~varying] <= mean[~varying]) & (mean[~varying] <= upper[~varying])):
        value = 0.0
    elif not varying.any():
        value = 1.0
    else:
        index = np.flatnonzero(varying)
        value = float(multivariate_normal.cdf(
            upper[index], mean[index], covariance[np.ix_(index, index)], allow_singular=True,
            maxpts=NORMAL_MAXPTS * index.size, abseps=NORMAL_ABSEPS, releps=0.0,
            lower_limit=lower[index]))
    return JointYield("normal-exact", min(max(value, 0.0), 1.0), None, 0, failures,
                      most_failing(failures))

