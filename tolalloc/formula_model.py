"""The formula model in the pipeline: true statistics of a compiled formula, and allocation
verified on it.

:func:`evaluate` gives the :class:`~tolalloc.stack.StackResult` every output reads, with the
numbers that a nonlinear output needs (:mod:`tolalloc.nonlinear`): the nominal is the formula
at the nominal, the worst case its true extreme over the bands (searched, verified by
evaluation; the linearised worst case stays in the analysis beside it), the mean the
second-order Taylor mean f(mu) + 1/2 sum f_jj sigma_j^2 and sigma the first-order RSS at the
mean. The per-row table (sensitivities, shares) is the linearisation at the nominal.

Where the formula is not linear over the bands (:func:`tolalloc.nonlinear.nonlinearity`: a
kink at the mean, second-order terms, sensitivities that disagree at the band ends), those
Taylor numbers mislead (the pin-in-bore clearance at its nominal: first-order mean 0.012 mm,
true 0.0090459), so :func:`simulated` replaces mean, sigma, Cp / Cpk and the predicted yield
by those of the run's Monte Carlo of the formula (the predicted yield by the rare-event
estimate where one was made), and keeps the Taylor numbers beside them as ``linearised``.
Cp and Cpk of a simulated distribution are the percentile (ISO 22514-2, Clements 1989)
indices: Cp = (U - L) / (X99.865 - X0.135), Cpk = min((U - X50) / (X99.865 - X50),
(X50 - L) / (X50 - X0.135)), which equal the usual ones for a normal output.

:func:`allocate` works on the linearised stack, then checks the bands it returns on the formula
itself (the true worst case for the worst-case criterion, the second-order mean -+ z sigma for
the statistical one). Where the check fails it narrows the window the linear allocation aims
at by what the formula overshot, re-linearises at the new bands' centres and allocates again,
up to :data:`ITERATIONS` times; if the check still fails it says by how much and why. The
allocation's ``achieved`` numbers are then the formula's own on the allocated bands (true
worst case, second-order mean, sigma, the criterion range's margins), not the linear step's.
:func:`allocate_outputs` does the same for several formula outputs and their one joint
allocation (tolalloc.allocation.allocate_outputs of their linearisations): each output's window
narrowed by its own formula's overshoot, every formula re-linearised at the bands' centres.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from .allocation import (JointAllocation, OutputAchieved, allocate as allocate_linear,
                         allocate_outputs as allocate_linear_outputs, allocated_stack,
                         coverage_factor, window_size)
from .nonlinear import FormulaAnalysis, analyse as analyse_formula
from .outputs import Output, output_stack
from .project import formula_stack
from .stack import Stack, StackResult, analyse, row_directions

#: re-linearisations the allocation tries before it gives up
ITERATIONS = 8
#: what the verification allows beyond the window (relative to its width)
SLACK = 1e-9


def evaluate(stack: Stack, formula, lower: float, upper: float
             ) -> tuple[StackResult, FormulaAnalysis]:
    """(statistics with the formula's true numbers, the full nonlinear analysis)."""
    analysis = analyse_formula(formula, stack.contributors, lower, upper,
                               directions=row_directions(stack))
    linear = analyse(stack, lower, upper)
    statistics = analysis.statistics
    mean = (statistics.second_order_mean if math.isfinite(statistics.second_order_mean)
            else statistics.value_at_mean)
    worst = (analysis.worst_case.minimum, analysis.worst_case.maximum)
    result = dataclasses.replace(
        linear, nominal={"total": analysis.nominal}, mean={"total": mean},
        at_mean_inputs={"total": statistics.value_at_mean}, worst_case={"total": worst},
        rss_mean=mean, rss_sigma=statistics.sigma, statistical=dict(analysis.statistical))
    return result, analysis


#: what the statistics of a formula rest on (``statistical['basis']``)
LINEARISED, SIMULATED, RARE_EVENT = "first-order", "monte-carlo", "rare-event"


def simulated(result: StackResult, analysis: FormulaAnalysis, monte_carlo, rare=None
              ) -> StackResult:
    """``result`` with the statistics of the simulated distribution where the formula is not
    linear over the bands (module docstring), else with ``basis`` first-order.

    monte_carlo : the run's MonteCarloResult of these bands (None: none was run, the Taylor
        numbers stay);  rare : its tolalloc.rare.RareYield, for the predicted yield
    """
    statistical = dict(result.statistical)
    if not analysis.nonlinearity or monte_carlo is None:
        statistical.update(basis=LINEARISED, method="first-order Taylor at the mean, normal "
                           "approximation", nonlinearity=list(analysis.nonlinearity))
        return dataclasses.replace(result, statistical=statistical)
    lower, upper = result.lower_limit, result.upper_limit
    q = monte_carlo.total.percentiles
    low, median, high = q["0.135"], q["50"], q["99.865"]
    z_upper = 3.0 * (upper - median) / (high - median) if high > median else math.inf
    z_lower = 3.0 * (median - lower) / (median - low) if median > low else math.inf
    cp = (upper - lower) / (high - low) if high > low else math.inf
    predicted, basis = monte_carlo.yield_, SIMULATED
    method = (f"the Monte Carlo of the formula ({monte_carlo.samples:,} samples): mean and std "
              "of the samples, Cp / Cpk by percentiles (ISO 22514-2), the simulated yield")
    if rare is not None:
        predicted, basis = rare.yield_, RARE_EVENT
        method += f"; the predicted yield is the rare-event estimate ({rare.method})"
    # the Taylor numbers, also when ``result`` already holds the simulated ones
    linearised = dict(result.statistical.get("linearised", result.statistical))
    mean, sigma = monte_carlo.mean, monte_carlo.std
    statistical = dict(mean=mean, sigma=sigma, cp=cp, cpk=min(z_upper, z_lower) / 3.0,
                       z_upper=z_upper, z_lower=z_lower, predicted_yield=predicted,
                       dpmo=(1.0 - predicted) * 1e6, basis=basis, method=method,
                       nonlinearity=list(analysis.nonlinearity), linearised=linearised)
    return dataclasses.replace(result, mean={"total": mean}, rss_mean=mean, rss_sigma=sigma,
                               statistical=statistical)


def _criterion_range(result: StackResult, criterion: str, z: float) -> tuple[float, float]:
    """The output range the criterion judges, on the formula itself (``result`` of
    :func:`evaluate`): the true worst case, or the second-order mean -+ z sigma."""
    if criterion == "worst-case":
        return result.worst_case["total"]
    return result.rss_mean - z * result.rss_sigma, result.rss_mean + z * result.rss_sigma


def _meets(low: float, high: float, lower: float, upper: float) -> bool:
    """The criterion's range inside the window, within :data:`SLACK` of its size."""
    slack = SLACK * window_size(lower, upper)
    return low >= lower - slack and high <= upper + slack


def _narrowed(target: tuple[float, float], found: tuple[float, float], lower: float,
              upper: float) -> tuple[float, float]:
    """The window the linear allocation aims at next: ``target`` narrowed by what the formula
    overshot the window by."""
    return (target[0] + max(0.0, lower - found[0]), target[1] - max(0.0, found[1] - upper))


def _centres(bands: Stack) -> np.ndarray:
    """Where the formula is linearised next: the allocated bands' centres  [mm]."""
    return np.array([c.nominal + 0.5 * (c.lower + c.upper) for c in bands.contributors])


def _what(criterion: str, z: float) -> str:
    return "true worst case" if criterion == "worst-case" else f"second-order mean -+ {z:.4g} sigma"


def _times(count: int, word: str = "time") -> str:
    return f"{count} {word}{'' if count == 1 else 's'}"


def _kept(rows) -> tuple:
    """The allocated rows with their workbook bands back (an allocation that failed)."""
    return tuple(dataclasses.replace(r, lower=r.old_lower, upper=r.old_upper,
                                     width=r.old_upper - r.old_lower, cost=None) for r in rows)


#: why a row whose slope is zero where the formula is linearised keeps its band: unlike a
#: linear stack's zero-sensitivity row, its band can still move the output (the pin-in-bore
#: clearance's position rows, zero slope at their nominal through a square root's kink, take
#: its true worst case from 0.0141 to 0 mm)
ZERO_SLOPE = ("zero slope where the formula is linearised (the bands' centres): its band is "
              "kept; the formula's true worst case and its Monte Carlo include it")


def _zero_slope(rows) -> tuple:
    """The allocated rows, each kept for a zero linear sensitivity with :data:`ZERO_SLOPE`."""
    return tuple(dataclasses.replace(r, reason=ZERO_SLOPE) if r.at_limit == "zero-sensitivity"
                 else r for r in rows)


def allocate(stack: Stack, formula, lower: float, upper: float, *, method: str, criterion: str,
             yield_target: float):
    """(AllocationResult, allocated stack or None): the linear allocation, verified and
    re-linearised on the formula (module docstring); a row kept for a zero slope says so
    (:data:`ZERO_SLOPE`)."""
    result, allocated = _allocate(stack, formula, lower, upper, method=method,
                                  criterion=criterion, yield_target=yield_target)
    return dataclasses.replace(result, rows=_zero_slope(result.rows)), allocated


def _allocate(stack: Stack, formula, lower: float, upper: float, *, method: str,
              criterion: str, yield_target: float):
    z = coverage_factor(yield_target, math.isfinite(lower) and math.isfinite(upper)) \
        if criterion == "statistical" else 0.0
    rows, unit = stack.contributors, stack.unit
    target = (lower, upper)
    linearised = stack
    history = []
    for iteration in range(1, ITERATIONS + 1):
        result = allocate_linear(linearised, *target, method=method, criterion=criterion,
                                 yield_target=yield_target)
        if result.status != "optimal":
            note = (f" (the linear allocation aimed at [{target[0]:.6g}, {target[1]:.6g}] after "
                    f"{_times(iteration - 1, 're-linearisation')}, to make room for the "
                    "formula's curvature)" if iteration > 1 else "")
            return dataclasses.replace(result, message=result.message + note), None
        bands = allocated_stack(linearised, result)
        evaluated = evaluate(bands, formula, lower, upper)[0]
        low, high = _criterion_range(evaluated, criterion, z)
        history.append((low, high))
        if _meets(low, high, lower, upper):
            aim = (f" To leave room for the formula's curvature the linear allocation aimed at "
                   f"[{target[0]:.6g}, {target[1]:.6g}] {unit}, re-linearised "
                   f"{_times(iteration - 1)} at the new bands' centres." if iteration > 1 else "")
            message = (f"{method} allocation ({criterion}) of the formula model meets the window "
                       f"[{lower:.6g}, {upper:.6g}] {unit}: the {_what(criterion, z)} of the "
                       f"allocated bands, evaluated on the formula, is [{low:.6g}, {high:.6g}] "
                       f"{unit}.{aim} Linear step: {result.message}")
            allocated = dataclasses.replace(bands, function=formula.evaluate_columns)
            achieved = dict(result.achieved, worst_case_min=evaluated.worst_case["total"][0],
                            worst_case_max=evaluated.worst_case["total"][1],
                            mean=evaluated.rss_mean, sigma=evaluated.rss_sigma,
                            predicted_yield=evaluated.statistical["predicted_yield"],
                            lower_margin=low - lower, upper_margin=upper - high)
            return dataclasses.replace(result, message=message, achieved=achieved), allocated
        target = _narrowed(target, (low, high), lower, upper)
        if not target[0] < target[1]:
            break
        # the workbook's rows again (their bands and envelopes bound the allocation), the
        # formula linearised where the allocated bands sit
        linearised = formula_stack(formula, rows, unit, point=_centres(bands))
    low, high = history[-1]
    message = (f"{method} allocation ({criterion}) of the formula model cannot be verified: after "
               f"{_times(len(history), 'linear allocation')}, re-linearised "
               f"at the new bands' centres each time, the formula's "
               f"{'true worst case' if criterion == 'worst-case' else 'statistical range'} is "
               f"still [{low:.6g}, {high:.6g}] {unit} against the window [{lower:.6g}, "
               f"{upper:.6g}]: the formula curves too much over these bands for a linear "
               "allocation to reach the window; narrow the envelopes (or Min width) of the rows "
               "with the largest curvature, or widen the window.")
    failed = dataclasses.replace(result, status="infeasible", cost=None, message=message,
                                 achieved={}, rows=_kept(result.rows))
    return failed, None


def allocate_outputs(stack: Stack, outputs: Sequence[Output], *, method: str, criterion: str
                     ) -> JointAllocation:
    """:func:`_allocate_outputs`, a row kept for a zero slope saying so (:data:`ZERO_SLOPE`)."""
    result = _allocate_outputs(stack, outputs, method=method, criterion=criterion)
    return dataclasses.replace(result, rows=_zero_slope(result.rows))


def _allocate_outputs(stack: Stack, outputs: Sequence[Output], *, method: str, criterion: str
                      ) -> JointAllocation:
    """The joint allocation of formula outputs (tolalloc.allocation.allocate_outputs of each
    formula linearised), verified and re-linearised on every formula as :func:`allocate` does
    for one: every output's window narrowed by what its formula overshot, every formula
    re-linearised at the new bands' centres, up to :data:`ITERATIONS` joint allocations.

    stack : the shared stack (the workbook's bands, envelopes and min widths);  outputs : each
        with its formula, its sensitivities and offset the formula's linearisation at the
        nominal (tolalloc.project.shared_outputs)
    Returns the JointAllocation whose outputs' numbers are the formulas' own on the allocated
    bands (true worst case, second-order mean, sigma; the margins of the criterion's range),
    or, status 'infeasible', the one that says which output misses and by how much.
    """
    z = [coverage_factor(o.yield_target, math.isfinite(o.lower_limit)
                         and math.isfinite(o.upper_limit)) if criterion == "statistical" else 0.0
         for o in outputs]
    rows = stack.contributors
    plain = dataclasses.replace(stack, function=None)
    current = list(outputs)  # each formula with its linearisation at the current point
    targets = [(o.lower_limit, o.upper_limit) for o in outputs]
    for iteration in range(1, ITERATIONS + 1):
        aimed = [dataclasses.replace(o, formula=None, lower_limit=t[0], upper_limit=t[1])
                 for o, t in zip(current, targets)]
        result = allocate_linear_outputs(plain, aimed, method=method, criterion=criterion)
        narrowed = [(o, t) for o, t in zip(outputs, targets)
                    if t != (o.lower_limit, o.upper_limit)]
        if result.status != "optimal":
            if narrowed:
                result = dataclasses.replace(result, message=result.message + (
                    f" (the linear allocation aimed at {_aims(narrowed)} after "
                    f"{_times(iteration - 1, 're-linearisation')} at the new bands' centres, to "
                    "make room for the formulas' curvature)"))
            return result
        bands = result.allocated_stack(stack)
        evaluated = [evaluate(output_stack(bands, o), o.formula, o.lower_limit, o.upper_limit)[0]
                     for o in current]
        found = [_criterion_range(e, criterion, zk) for e, zk in zip(evaluated, z)]
        misses = [not _meets(*f, o.lower_limit, o.upper_limit) for f, o in zip(found, outputs)]
        if not any(misses):
            aim = (f" To leave room for the formulas' curvature the linear allocation aimed at "
                   f"{_aims(narrowed)}, re-linearised {_times(iteration - 1)} at the new bands' "
                   "centres." if narrowed else "")
            what = ("true worst case" if criterion == "worst-case" else
                    "second-order mean -+ z sigma (z of the output's yield target)")
            ranges = "; ".join(f"{o.name} [{f[0]:.6g}, {f[1]:.6g}] {o.unit} in [{o.lower_limit:.6g}"
                               f", {o.upper_limit:.6g}]" for o, f in zip(outputs, found))
            message = (f"{method} allocation ({criterion}) of the formula outputs meets all "
                       f"{len(outputs)} windows: the {what} of the allocated bands, evaluated "
                       f"on each formula: {ranges}.{aim} "
                       f"Linear step: {result.message}")
            return dataclasses.replace(result, message=message, outputs=_on_formulas(
                result.outputs, outputs, evaluated, found, [a.binds for a in result.outputs]))
        targets = [_narrowed(t, f, o.lower_limit, o.upper_limit) if miss else t
                   for t, f, o, miss in zip(targets, found, outputs, misses)]
        empty = [o.name for o, t in zip(outputs, targets) if not t[0] < t[1]]
        if empty:
            stop = (f"the window the linear allocation would aim at next is empty for "
                    f"{', '.join(empty)} (its formula overshoots by more than the window)")
            break
        point = _centres(bands)  # the workbook's rows again, the formulas linearised there
        current = [_linearised(o, rows, point) for o in outputs]
    else:
        stop = f"the limit of {_times(ITERATIONS, 'joint allocation')} is reached"
    said = "; ".join(_miss(o, f, criterion, zk) for o, f, zk, miss
                     in zip(outputs, found, z, misses) if miss)
    again = (", the formulas re-linearised at the allocated bands' centres between them"
             if iteration > 1 else "")
    message = (f"{method} allocation ({criterion}) of the formula outputs cannot be verified: "
               f"after {_times(iteration, 'joint linear allocation')}{again}, {said}; {stop}: "
               "the formulas curve too much over these bands for a linear allocation to reach "
               "the windows; narrow the envelopes (or Min width) of the rows with the largest "
               "curvature, or widen the windows.")
    return dataclasses.replace(result, status="infeasible", cost=None, message=message,
                               rows=_kept(result.rows),
                               outputs=_on_formulas(result.outputs, outputs, evaluated, found,
                                                    misses))


def _linearised(output: Output, rows, point: np.ndarray) -> Output:
    """``output`` with its formula's linearisation at ``point`` as its sensitivities and offset."""
    linear = formula_stack(output.formula, rows, output.unit, point=point)
    return dataclasses.replace(output, sensitivities=linear.sensitivities,
                               offset=linear.base["total"])


def _aims(narrowed) -> str:
    return ", ".join(f"{o.name} [{t[0]:.6g}, {t[1]:.6g}] {o.unit}" for o, t in narrowed)


def _miss(output: Output, found: tuple[float, float], criterion: str, z: float) -> str:
    """How far an output's formula is outside its window."""
    low, high = found
    beyond = []
    if low < output.lower_limit:
        beyond.append(f"{output.lower_limit - low:.6g} {output.unit} below its lower limit")
    if high > output.upper_limit:
        beyond.append(f"{high - output.upper_limit:.6g} {output.unit} above its upper limit")
    return (f"{output.name}'s formula still reaches a {_what(criterion, z)} of [{low:.6g}, "
            f"{high:.6g}] {output.unit} against its window [{output.lower_limit:.6g}, "
            f"{output.upper_limit:.6g}] ({' and '.join(beyond)})")


def _on_formulas(linear: Sequence[OutputAchieved], outputs: Sequence[Output], evaluated,
                 found, binds) -> tuple[OutputAchieved, ...]:
    """Each output's numbers on its formula (true worst case, second-order mean, sigma, the
    margins of the criterion's range to its own window)."""
    return tuple(dataclasses.replace(
        a, worst_case_min=e.worst_case["total"][0], worst_case_max=e.worst_case["total"][1],
        mean=e.rss_mean, sigma=e.rss_sigma, lower_margin=f[0] - o.lower_limit,
        upper_margin=o.upper_limit - f[1], binds=bool(b))
        for a, o, e, f, b in zip(linear, outputs, evaluated, found, binds))
