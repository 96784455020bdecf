"""The one pipeline: project -> stack -> evaluation (-> allocation, profile, Monte Carlo).

Adapters (the workbook reader and writer, the CLI) call :func:`run` and nothing deeper.
Before any heavy work the Monte Carlo's time is estimated and a run longer than the Settings
key ``max_seconds`` refused; the Monte Carlo then runs under that limit, counted from its
start, stopping between chunks when it reaches it (:mod:`tolalloc.budget`).

Besides the results (:mod:`tolalloc.results`), a run reports what the model itself has to
say (``RunResult.messages``, each an error of the design or a warning):

* a nominal design that interferes: a profile modification whose stage-2 backlash is
  negative (docs/model.md 3.1), named with its cells;
* where the modification's first contact is not at phi0 (docs/model.md 3.1, 3.3) and where
  the linear stage 2 the statistics use differs materially (more than
  :data:`MATERIAL_SHARE` of the window) from the first-contact model within the error bands
  (:func:`tolalloc.rv.first_contact_check`, docs/model.md 3.4);
* mean shifts of unknown direction (normal rows with Cp and Cpk < Cp and no
  ``shift_direction``): both sides are evaluated (statistics, Monte Carlo with the same
  random numbers, exact) and the worse is reported (:func:`worse_side`, docs/model.md 6.6).
  The allocation, when asked for, is made on the side the statistics call worse on the
  workbook's bands; where the side reported after allocation differs, a warning says what
  the allocated bands give on it.
"""
from __future__ import annotations

import dataclasses
import math
import secrets
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from . import budget, montecarlo, rv, whatif
from .allocation import JOINT_METHODS, allocate, allocate_outputs, allocated_stack
from .document import error, warning
from .errors import InputError, TimeLimitError
from .formatting import percent
from .outputs import joint_yield, joint_yield_normal, shift_conflicts
from .profile import paper_comparison
from .project import Project, build_stack, output_project, shared_outputs, stage2_error_ranges
from .rare import rare_yield
from .results import OutputsRunResult, RunResult, ShiftSides, SideResult
from .schema import OUTPUTS_SHEET
from .sensitivity import linear_differences, sobol
from .stack import Stack, StackResult, analyse, stage_rows, unknown_shift_rows


#: a gap between the linear and the first-contact stage 2 above this share of the window
#: (of the linear stage-2 worst-case span for an open window) is reported.
MATERIAL_SHARE = 0.01


@dataclass(frozen=True)
class RunOptions:
    """Overrides from the command line; ``None`` keeps the workbook's setting.

    workers : Monte Carlo threads (default: every core this process may use)
    executor : a ``concurrent.futures.Executor`` that runs the Monte Carlo's chunk ranges
        instead (a process pool, ``distributed.Client(address).get_executor()``); the numbers
        are the same whatever runs them
    deadline : time.time() after which the Monte Carlo stops between chunks, raising
        TimeLimitError (a caller's limit, ``tolalloc batch --timeout``; the Settings key
        ``max_seconds`` sets its own, tolalloc.budget)
    rare_yield : also estimate each side's failure rate at ppm level with its interval
        (tolalloc.rare: exact, plain Monte Carlo or importance sampling with FORM / SORM);
        None keeps the Settings key ``rare_yield``
    sobol : also compute the Sobol first-order and total indices of the reported bands
        (tolalloc.sensitivity); None keeps the Settings key ``sobol``
    allocation : an allocation made elsewhere (an AllocationResult over the same rows), taken
        in place of the Settings' method: one output's view of the joint allocation
        (:func:`run_outputs`), so that its run judges the bands as submitted and allocated
    estimate : the run's time estimate made by its caller (tolalloc.budget.Estimate: one
        output's part of :func:`run_outputs`' estimate), used in place of a new pilot
    """

    samples: int | None = None
    seed: int | None = None
    progress: Callable[[int, int], None] | None = field(default=None, compare=False)
    workers: int | None = None
    executor: object = field(default=None, compare=False)
    deadline: float | None = None
    rare_yield: bool | None = None
    sobol: bool | None = None
    allocation: object = field(default=None, compare=False)
    estimate: object = field(default=None, compare=False)


def worse_side(sides: Sequence[SideResult]) -> tuple[SideResult, str]:
    """The side with the lower yield, and what decided it (docs/model.md 6.6).

    In order, the first measure on which the sides differ decides, the lower value being
    worse: the Monte Carlo yield (both sides use the same random numbers, so the comparison
    is paired), the exact yield (where the sides differ by more than the method's own error
    estimates: yields of 1e-16 far outside the window differ by grid noise alone), the
    six-sigma Cpk, the predicted yield. Where all agree the +1 side is reported ('tie').
    """
    measures = (("monte-carlo", lambda s: s.simulated_yield),
                ("exact", lambda s: None if s.exact is None else s.exact.yield_),
                ("cpk", lambda s: s.evaluation.statistical["cpk"]),
                ("predicted-yield", lambda s: s.evaluation.statistical["predicted_yield"]))
    for basis, measure in measures:
        values = [measure(s) for s in sides]
        if any(v is None for v in values) or len(set(values)) == 1:
            continue
        if basis == "exact" and (max(values) - min(values)
                                 <= sum(s.exact.error_estimate for s in sides)):
            continue
        return min(zip(values, sides), key=lambda pair: pair[0])[1], basis
    return next(s for s in sides if s.side > 0), "tie"


def run(project: Project, options: RunOptions | None = None) -> RunResult:
    """Evaluate a project: the stack statistics, then (as the settings ask) the profile
    optimiser, the allocation, and the yield (Monte Carlo and/or exact) of the allocated
    bands where allocation succeeded, else of the workbook's bands; with mean shifts of
    unknown direction, on both sides (module docstring). Where an allocation succeeded the
    workbook's bands as submitted get their own yield too, on their own worse side
    (``RunResult.submitted``)."""
    options = options or RunOptions()
    settings = project.settings
    if project.outputs:  # never the Settings' window alone in place of the outputs'
        raise InputError([f"{OUTPUTS_SHEET}: this workbook has {len(project.outputs)} outputs; "
                          "run them with tolalloc.pipeline.run_outputs"])
    lower, upper = settings.lower_limit, settings.upper_limit
    base = build_stack(project)
    unknown = tuple(unknown_shift_rows(base))
    stacks = {side: dataclasses.replace(base, shift_side=side)
              for side in ((1.0, -1.0) if unknown else (1.0,))}
    samples = options.samples if options.samples is not None else settings.samples
    estimate = (options.estimate if options.estimate is not None else
                budget.estimate(settings, base, samples=samples, workers=options.workers,
                                sobol=options.sobol, rare_yield=options.rare_yield))
    budget.enforce(estimate, settings)  # before any heavy work
    formula_analyses = {}
    if settings.is_formula:  # the true numbers of the formula (tolalloc.formula_model)
        from . import formula_model

        evaluations = {}
        for side, stack in stacks.items():
            evaluations[side], formula_analyses[side] = formula_model.evaluate(
                stack, project.formula, lower, upper)
    else:
        evaluations = {side: analyse(stack, lower, upper) for side, stack in stacks.items()}
    profile = comparison = None
    if settings.is_rv and settings.optimise_profile:
        profile, comparison = _optimise_profile(project)
    allocation = allocation_side = None
    allocated: dict[float, Stack] = {}
    allocated_evaluations: dict[float, StackResult] = {}
    if settings.method != "none" or options.allocation is not None:
        allocation_side = worse_side([SideResult(side, e) for side, e in evaluations.items()])[0].side
        if options.allocation is not None:
            allocation = options.allocation
        elif settings.is_formula:
            allocation, verified = formula_model.allocate(
                stacks[allocation_side], project.formula, lower, upper, method=settings.method,
                criterion=settings.criterion, yield_target=settings.yield_target)
        else:
            allocation = allocate(stacks[allocation_side], lower, upper, method=settings.method,
                                  criterion=settings.criterion, yield_target=settings.yield_target)
        if allocation.status == "optimal":
            for side, stack in stacks.items():
                # a formula's own allocation is verified on it; one made elsewhere (the joint
                # allocation, verified on every formula) is applied to the formula's stack and
                # evaluated on it
                allocated[side] = (dataclasses.replace(verified, shift_side=side)
                                   if settings.is_formula and options.allocation is None
                                   else allocated_stack(stack, allocation))
                if settings.is_formula:
                    allocated_evaluations[side], formula_analyses[("allocated", side)] = \
                        formula_model.evaluate(allocated[side], project.formula, lower, upper)
                else:
                    allocated_evaluations[side] = analyse(allocated[side], lower, upper)
    finals = {side: allocated.get(side, stack) for side, stack in stacks.items()}
    seed = options.seed if options.seed is not None else settings.seed
    if seed is None:
        seed = secrets.randbits(32)  # recorded in every output, so the run can be repeated
    started: list[float] = []  # when the first Monte Carlo started (max_seconds counts from it)

    def deadline() -> float:
        if not started:
            started.append(time.time())
        return min(started[0] + settings.max_seconds,
                   math.inf if options.deadline is None else options.deadline)

    def sampled(simulation, *args, what: str = "the Monte Carlo", **kwargs):
        """A Monte Carlo (or ``what`` else samples) under the run's deadline; past
        max_seconds, budget.overrun's error (past the caller's own deadline, the sampler's
        error for the caller to word)."""
        try:
            return simulation(*args, deadline=deadline(), **kwargs)
        except TimeLimitError:
            elapsed = time.time() - started[0]
            if elapsed >= settings.max_seconds:
                raise budget.overrun(settings, elapsed, estimate, what) from None
            raise

    def yields(stack: Stack):
        """(Monte Carlo, exact) of one set of bands, as the settings ask."""
        monte_carlo = exact = None
        if settings.yield_method in ("monte-carlo", "both"):
            # the same streams for every set of bands (spawning consumes a SeedSequence, so
            # a fresh one each time): paired comparisons (worse_side, submitted vs allocated)
            monte_carlo = sampled(montecarlo.simulate, stack, lower, upper, samples=samples,
                                  rng=_streams(seed)[0], stagger_angle=settings.stagger_angle,
                                  max_preload=settings.max_preload, progress=options.progress,
                                  workers=options.workers, executor=options.executor)
        if settings.yield_method in ("exact", "both"):
            from .exact import exact_yield

            exact = exact_yield(stack, lower, upper)
        return monte_carlo, exact

    def simulated(side_result: SideResult, bands: str, rare=None) -> SideResult:
        """A formula's statistics from its Monte Carlo where it is not linear over the bands
        (tolalloc.formula_model.simulated)."""
        if not settings.is_formula:
            return side_result
        key = ("allocated", side_result.side) if bands == "allocated" else side_result.side
        evaluation = formula_model.simulated(side_result.evaluation, formula_analyses[key],
                                             side_result.monte_carlo, rare)
        return dataclasses.replace(side_result, evaluation=evaluation)

    sides = [simulated(SideResult(side, allocated_evaluations.get(side, evaluations[side]),
                                  *yields(final)), "allocated" if side in allocated else "workbook")
             for side, final in finals.items()]
    reported, basis = worse_side(sides) if unknown else (sides[0], "")
    side = reported.side
    submitted = reported
    if side in allocated:
        as_submitted = [simulated(SideResult(s, evaluations[s], *yields(stack)), "workbook")
                        for s, stack in stacks.items()]
        submitted = worse_side(as_submitted)[0] if unknown else as_submitted[0]
        evaluations.update((s.side, s.evaluation) for s in as_submitted)
        allocated_evaluations.update((s.side, s.evaluation) for s in sides)
    else:
        evaluations.update((s.side, s.evaluation) for s in sides)
    what_if, what_if_warning = _what_if(
        stacks[submitted.side], evaluations[submitted.side], lower, upper, allocation,
        min(samples, whatif.SAMPLES),
        lambda stack, n: simulate_what_if(stack, lower, upper, samples=n, rng=_streams(seed)[0],
                                          workers=options.workers, executor=options.executor,
                                          deadline=deadline()))
    design = None
    if settings.is_rv and settings.stagger_fraction is not None:
        design = sampled(
            montecarlo.choose_stagger_angle, finals[side], fraction=settings.stagger_fraction,
            max_preload=settings.max_preload if settings.max_preload is not None else math.inf,
            samples=samples, rng=_streams(seed)[1], workers=options.workers,
            executor=options.executor)
    warnings = list(project.warnings)
    errors = []
    first_contact = None
    if settings.is_rv and project.stage in (None, "stage2"):  # not of stage 1 or 3 alone
        first_contact, errors, notes = _stage2_warnings(project, stacks[side], finals[side])
        warnings += notes
    shift_sides = None
    if unknown:
        shift_sides = ShiftSides(unknown, tuple(sides), side, basis, allocation_side,
                                 submitted.side)
        warnings += _shift_warnings(shift_sides, settings, allocation, submitted)
    if settings.is_formula:
        warnings += [w for w in formula_analyses[side].warnings if w not in warnings]
    rare = None
    if settings.rare_yield if options.rare_yield is None else options.rare_yield:
        rare = sampled(rare_yield, finals[side], lower, upper,
                       np.random.default_rng(_streams(seed)[2]), what="the rare-event yield")
        if settings.is_formula:  # the reported bands' predicted yield, where it is simulated
            table = allocated_evaluations if side in allocated else evaluations
            table[side] = simulated(SideResult(side, table[side], reported.monte_carlo),
                                    "allocated" if side in allocated else "workbook",
                                    rare).evaluation
        if settings.stagger_angle or settings.max_preload is not None:
            warnings.append("The rare-event yield (rare_yield) is of the assembled total "
                            "without staggered assembly or the preload limit; the Monte Carlo "
                            "models them.")
    indices = None
    if settings.sobol if options.sobol is None else options.sobol:
        table = allocated_evaluations if side in allocated else evaluations
        indices = sampled(sobol, finals[side], np.random.default_rng(_streams(seed)[3]),
                          shares=[r.variance_share for r in table[side].rows],
                          what="the Sobol indices")
        differences = linear_differences(indices)
        if differences:
            warnings.append("The Sobol indices differ from the linear variance shares (the "
                            "model is not linear over the bands: interactions, a kink or a "
                            "binding contact); rank the contributors by the total index: "
                            + "; ".join(differences))
        if settings.stagger_angle or settings.max_preload is not None:
            warnings.append("The Sobol indices (sobol) are of the assembled total without "
                            "staggered assembly or the preload limit; the Monte Carlo models "
                            "them.")
    if what_if_warning:
        warnings.append(what_if_warning)
    messages = tuple(map(error, errors)) + tuple(map(warning, warnings))
    return RunResult(project, stacks[side], evaluations[side], messages=messages,
                     profile=profile, profile_comparison=comparison, allocation=allocation,
                     allocated_stack=allocated.get(side),
                     allocated_evaluation=allocated_evaluations.get(side), seed=seed,
                     samples=samples, monte_carlo=reported.monte_carlo, exact=reported.exact,
                     stagger_design=design, shift_sides=shift_sides,
                     first_contact=first_contact, formula=formula_analyses.get(side),
                     submitted=submitted, rare_yield=rare, what_if=what_if,
                     sensitivity=indices)


def run_outputs(project: Project, options: RunOptions | None = None) -> OutputsRunResult:
    """Evaluate a workbook with an Outputs sheet (tolalloc.outputs): with a Settings method,
    first one allocation for every output's window at once (least-cost, min-change or
    centering, tolalloc.allocation.allocate_outputs; an RV stage output's run gets its own
    stage's rows of it); then each output's own :func:`run` on the final
    bands, as the workbook of that output alone would be run (one seed for all), and the
    joint yield over the shared rows (Monte Carlo; exact where every row is normal and the
    outputs are linear). Every output's run and the joint Monte Carlo are estimated before
    any work and held to one max_seconds (tolalloc.budget.estimate_outputs)."""
    options = options or RunOptions()
    settings = project.settings
    stack, outputs = shared_outputs(project)
    seed = options.seed if options.seed is not None else settings.seed
    if seed is None:
        seed = secrets.randbits(32)
    samples = options.samples if options.samples is not None else settings.samples
    warnings = []
    allocation = None
    final = stack
    if settings.method not in ("none",) + JOINT_METHODS:
        raise InputError([f"{settings.cells.get('method', 'Settings method')}: several outputs "
                          f"are allocated by one of {', '.join(JOINT_METHODS)} (one allocation "
                          f"for every window), not {settings.method}; set method to one of them "
                          "or none"])
    rare = settings.rare_yield if options.rare_yield is None else options.rare_yield
    open_sides = [f"{spec.cells.get(key, OUTPUTS_SHEET)}: the output '{spec.name}' has no "
                  f"{side} limit, and the rare-event yield (rare_yield) is of a window with "
                  "both: give it one, or run without the rare-event yield (--set rare_yield=no)"
                  for spec in project.outputs if rare
                  for key, side, value in (("lower_limit", "lower", spec.lower_limit),
                                           ("upper_limit", "upper", spec.upper_limit))
                  if not math.isfinite(value)]
    if open_sides:
        raise InputError(open_sides)
    # one limit for the whole run: every output's run and the joint Monte Carlo together
    # within max_seconds, estimated before any work (tolalloc.budget)
    found = budget.estimate_outputs(project, samples=samples, workers=options.workers,
                                    sobol=options.sobol, rare_yield=options.rare_yield,
                                    shared=(stack, outputs))
    budget.enforce(found, settings)
    if settings.method != "none":
        allocated_outputs = outputs
        split = joint_split(settings.joint_yield_target, len(outputs))
        if split is not None and settings.criterion == "statistical":
            # Bonferroni: P(some output outside) <= sum_k (1 - t_k) <= 1 - joint target when
            # every t_k >= 1 - (1 - joint target) / K (normal approximation per output)
            allocated_outputs = tuple(dataclasses.replace(o, yield_target=max(o.yield_target,
                                                                              split))
                                      for o in outputs)
            raised = [o.name for o, a in zip(outputs, allocated_outputs)
                      if a.yield_target != o.yield_target]
            if raised:
                warnings.append(
                    f"joint_yield_target {percent(settings.joint_yield_target)}: the joint "
                    f"allocation holds {', '.join(raised)} to {percent(split)} each (1 - (1 - "
                    f"{percent(settings.joint_yield_target)}) / {len(outputs)}, a Bonferroni "
                    "split over the outputs: conservative, the joint yield may well be higher; "
                    "the joint Monte Carlo checks it); each output's own verdict keeps its own "
                    "yield target.")
        if settings.is_formula:  # verified and re-linearised on the formulas
            from .formula_model import allocate_outputs as allocate_formulas

            allocation = allocate_formulas(stack, allocated_outputs, method=settings.method,
                                           criterion=settings.criterion)
        else:
            allocation = allocate_outputs(stack, allocated_outputs, method=settings.method,
                                          criterion=settings.criterion)
        if allocation.status == "optimal":
            final = allocation.allocated_stack(stack)
        if settings.is_rv and (settings.stagger_angle > 0 or settings.max_preload is not None):
            warnings.append("The joint allocation is of the unstaggered stages and total, as the "
                            "allocation of one output is: stagger_angle and max_preload are not "
                            "in it; the total's own verdict and the joint Monte Carlo count the "
                            "allocated bands staggered.")
    started = time.time()
    limit = started + settings.max_seconds
    single = dataclasses.replace(options, seed=seed, samples=samples, deadline=(
        limit if options.deadline is None else min(limit, options.deadline)))

    def timed(what: str, work: Callable):
        """``work()`` under the run's one limit; past max_seconds the error names ``what``
        and the outputs done (past the caller's own deadline, its error as raised); bad
        input found on the way is said to be of ``what``."""
        try:
            return work()
        except TimeLimitError:
            elapsed = time.time() - started
            if elapsed >= settings.max_seconds:
                done = (f" ({', '.join(name for name, _ in results)} done)" if results
                        else "")
                raise budget.overrun(settings, elapsed, found, f"{what}{done}") from None
            raise
        except InputError as error:
            error.problems = [f"{what}: {problem}" for problem in error.problems]
            error.args = ("\n".join(error.problems),)
            raise

    results: list = []
    plain = dataclasses.replace(project, settings=dataclasses.replace(settings, method="none"))
    for k, spec in enumerate(project.outputs):
        if final is not stack:
            # each output run as the workbook of that output alone with the joint allocation
            # as its own: the workbook bands as submitted, and the allocated ones, each so
            # labelled
            alone = output_project(project, spec)
            ids = (None if spec.stage is None
                   else [stack.ids[j] for j in stage_rows(stack, spec.stage)])
            own = dataclasses.replace(single, allocation=allocation.for_output(
                k, spec.lower_limit, spec.upper_limit, ids))
        else:
            alone, own = output_project(plain, spec), single
        own = dataclasses.replace(own, estimate=found.outputs[k][1])
        results.append((spec.name, timed(f"the run of the output {spec.name}",
                                         lambda: run(alone, own))))
    results = tuple(results)
    if settings.is_formula and final is not stack and settings.criterion == "statistical":
        warnings.extend(_yield_misses(project.outputs, [single for _, single in results]))
    joint = timed("the joint Monte Carlo", lambda: joint_yield(
        final, outputs, samples=samples, seed=seed, deadline=single.deadline,
        **settings.joint_stagger))
    exact = None
    if all(c.distribution == "normal" for c in final.contributors) and not settings.is_formula \
            and not settings.is_rv:
        exact = joint_yield_normal(final, outputs)
    if settings.is_rv:
        warnings += _rv_joint_warnings(project, results)
    if settings.is_formula:
        warnings.append("The joint yield of the formula outputs is a Monte Carlo: every "
                        "output's formula evaluated on the same draw of the shared rows (no "
                        "exact joint yield for formulas).")
    if rare and all(single.rare_yield is not None for _, single in results):
        caveats = (["the total's rare-event yield is of the unstaggered total"]
                   if settings.is_rv and settings.stagger_angle > 0 else []) + (
            ["each output's rare-event yield takes its own worse side of the mean shifts of "
             "unknown direction, the joint Monte Carlo one side for all"]
            if unknown_shift_rows(final) else [])
        if caveats:
            warnings.append("The joint failure bounds from the outputs' rare-event yields are "
                            "not of quite the model of the joint Monte Carlo: "
                            + "; ".join(caveats) + ".")
    conflicts = shift_conflicts(final, outputs)
    if conflicts:
        warnings.append(f"{', '.join(conflicts)}: a mean shift of unknown direction (Cpk below "
                        "Cp, no Shift direction) raises one output and lowers another; each "
                        "output's own numbers take its worse side, the joint yield the side of "
                        "the first output using the row. Give the row a Shift direction.")
    if allocation is not None and allocation.status == "optimal":
        warnings.append(f"Each output is judged twice: on the workbook bands as submitted and on "
                        f"the bands of the joint {settings.method} allocation "
                        f"({settings.criterion}); the joint yield is of the allocated bands.")
    return OutputsRunResult(project, results, final, joint, exact, allocation,
                            tuple(map(warning, warnings)))


def _rv_joint_warnings(project: Project, results) -> list[str]:
    """What the RV outputs are (a stage alone, its rows), what their joint yield is and what
    it leaves out."""
    settings = project.settings
    found = ["The joint yield of the rv-reducer outputs is a Monte Carlo: every stage and the "
             "total evaluated on the same draw of the rows, stage 1's root term included (no "
             "exact joint yield: the root term is not linear)."]
    runs = dict(results)
    alone = [f"'{spec.name}' (stage {spec.stage.removeprefix('stage')}) "
             f"{len(runs[spec.name].stack.contributors)}" for spec in project.outputs
             if spec.stage not in (None, "total")]
    if alone:
        found.append(f"A stage output is that stage of the reducer alone, its rows only, out of "
                     f"the {len(project.contributors)}: {', '.join(alone)}; without the "
                     "staggered assembly and the profile optimiser, which are the total's.")
    if settings.stagger_angle > 0 and any(s.stage == "total" for s in project.outputs):
        limit = ("" if settings.max_preload is None
                 else f", inside only with the preload within max_preload "
                      f"{settings.max_preload:g} arcmin")
        found.append(f"stagger_angle {settings.stagger_angle:g} arcmin: the joint yield counts "
                     "an output of Stage total staggered, as its own verdict does (stage 2 at "
                     f"max(dphi2 - 4 delta', 0){limit}); the stage outputs unstaggered, as "
                     "their own verdicts are.")
    return found


def _yield_misses(specs, results) -> list[str]:
    """A warning for each formula output whose allocated bands, which the joint allocation
    verified by the normal approximation on its formula (second-order mean -+ z sigma inside
    the window), give a predicted yield (the run's, a Monte Carlo of the formula where it is
    not linear over the bands) below its yield target."""
    found = []
    for spec, single in zip(specs, results):
        statistical = single.allocated_evaluation.statistical
        if statistical["predicted_yield"] >= spec.yield_target:
            continue
        found.append(f"{spec.name}: the bands of the joint allocation meet its yield target by "
                     "the normal approximation on its formula (second-order mean -+ z sigma "
                     f"inside the window), but give a predicted yield of "
                     f"{percent(statistical['predicted_yield'])} ({statistical['method']}), "
                     f"below its yield target {percent(spec.yield_target)}: the formula's "
                     "distribution over the bands is not normal; allocate with the worst-case "
                     "criterion, or narrow the envelopes of its rows")
    return found


def joint_split(target: float | None, outputs: int) -> float | None:
    """The per-output yield that holds ``outputs`` outputs together to ``target`` by the
    Bonferroni inequality, 1 - (1 - target) / outputs; None without a target."""
    return None if target is None else 1.0 - (1.0 - target) / outputs


def simulate_what_if(stack, lower, upper, *, samples, rng, workers, executor, deadline):
    """One what-if point's Monte Carlo (tolalloc.montecarlo.simulate)."""
    return montecarlo.simulate(stack, lower, upper, samples=samples, rng=rng, workers=workers,
                               executor=executor, deadline=deadline)


def _what_if(stack: Stack, evaluation: StackResult, lower: float, upper: float, allocation,
             samples: int, simulate: Callable):
    """The what-if of the workbook bands as submitted (tolalloc.whatif): the exact method
    for a linear stack, else a Monte Carlo of ``samples`` with the run's seed for every
    point; the rows an optimal allocation changed each alone at its new band. Returns
    (what-if or None, the warning that says why there is none or None): a stack of more
    than whatif.MAX_ROWS rows, or the run's time limit reached, leaves it out."""
    if len(stack.contributors) > whatif.MAX_ROWS:
        return None, (f"no what-if in the report: the stack has {len(stack.contributors):,} "
                      f"rows, the what-if is made for at most {whatif.MAX_ROWS:,}")

    def monte_carlo(candidate: Stack):
        result = simulate(candidate, samples)
        return result.yield_, result.below_lower, result.above_upper

    allocated = ({r.id: (r.lower, r.upper) for r in allocation.rows}
                 if allocation is not None and allocation.status == "optimal" else None)
    try:
        return whatif.analyse(stack, lower, upper,
                              variance_shares=[r.variance_share for r in evaluation.rows],
                              monte_carlo=monte_carlo, samples=samples,
                              allocated=allocated), None
    except TimeLimitError:
        return None, ("no what-if in the report: its Monte Carlo reached the run's time limit "
                      "(max_seconds); raise max_seconds for it")


def _streams(seed: int) -> list[np.random.SeedSequence]:
    """The run's independent streams: Monte Carlo, stagger design, rare-event yield, Sobol
    indices (each the same as when there were only those before it: children by index)."""
    return np.random.SeedSequence(seed).spawn(4)


# --------------------------------------------------------------------------------------
# what the model says about the design
# --------------------------------------------------------------------------------------

def _arcmin(value: float) -> str:
    """Four decimals without a '-0.0000'."""
    return f"{round(value, 4) + 0.0:.4f}"


def _cell(settings, key: str) -> str:
    return f" ({settings.cells[key]})" if key in settings.cells else ""


def _stage2_warnings(project: Project, stack: Stack, final: Stack):
    """(first-contact check, errors, warnings) of the RV stage 2 (module docstring)."""
    settings = project.settings
    geometry = project.geometry()
    d_rrp, d_rp = settings.equidistant_modification, settings.shift_modification
    pair = (f"equidistant_modification d_rrp = {d_rrp:g} mm"
            f"{_cell(settings, 'equidistant_modification')}, shift_modification d_rp = "
            f"{d_rp:g} mm{_cell(settings, 'shift_modification')}")
    k1 = geometry.shortening_coefficient
    s = math.sqrt(1.0 - k1 * k1)
    phi0 = math.degrees(math.acos(k1))
    errors, notes = [], []
    nominal = float(rv.modification_backlash(geometry, d_rrp, d_rp))  # stage 2's base
    region = str(rv.first_contact_region(geometry, d_rrp, d_rp))
    if region == "interference":
        errors.append(f"the nominal design interferes: with {pair} the cycloid tip "
                    f"and root overlap the pins (normal clearance there d_rrp - d_rp = "
                    f"{d_rrp - d_rp:+.4g} mm < 0), so no unit can be assembled without "
                    "interference. Choose d_rrp >= d_rp and d_rrp > s d_rp "
                    f"(s = sqrt(1 - K1^2) = {s:.4f}); the paper's -0.040 / -0.070 mm gives "
                    "0.1095 arcmin (docs/model.md 3.1).")
    elif nominal < 0:
        errors.append(f"the nominal design interferes: with {pair} the modification "
                    f"backlash of stage 2 is {_arcmin(nominal)} arcmin, 2 (d_rrp - s d_rp) / (e Zc) "
                    f"with s = {s:.4f}: the profile overlaps the pins at phi0 = {phi0:.2f} deg "
                    "before any error is added. Choose d_rrp > s d_rp "
                    f"(here d_rrp > {s * d_rp:.4g} mm); the paper's -0.040 / -0.070 mm gives "
                    "0.1095 arcmin (docs/model.md 3.1).")
    if region == "two-point":
        angles = " and ".join(f"{math.degrees(a):.2f}"
                              for a in rv.contact_angles(geometry, d_rrp, d_rp))
        at_phi0 = rv.cycloid_error_coefficients(k1, settings.kn)["equidistant_modification_error"]
        here = rv.contact_error_coefficients(geometry, d_rrp, d_rp, settings.kn)
        scale = rv.stage2_scale(geometry)
        kink = 2.0 * rv.eccentricity_kink(geometry, d_rrp, d_rp) * scale
        notes.append(f"stage 2: with {pair} the profile first touches the pins at {angles} deg, "
                     f"not at phi0 = {phi0:.2f} deg (s d_rrp < d_rp): the modification backlash "
                     f"is 2 K1 sqrt(d_rrp^2 - d_rp^2) / (e Zc) = {_arcmin(nominal)} arcmin and the "
                     "stage-2 sensitivities are the derivatives at that contact (e.g. "
                     "equidistant_modification_error "
                     f"{here['equidistant_modification_error'] * scale:.2f} arcmin/mm, "
                     f"{at_phi0 * scale:.2f} at phi0). The eccentricity error has no derivative "
                     "there (the two contacts react to it with opposite signs): whatever its "
                     f"sign it lowers stage 2 by {kink:.2f} arcmin per mm of |error|, which the "
                     "linear model (sensitivity -2 kn) does not show (docs/model.md 3.3).")
    elif region == "tip":
        notes.append(f"stage 2: with {pair} (d_rrp = d_rp > 0) the first contact runs out to the "
                     "tip and root: the modification backlash is 0 and any error that closes the "
                     "tip clearance makes it interfere; the stage-2 sensitivities have no "
                     "derivative there and phi0's are used (docs/model.md 3.1).")
    if region == "interference":
        return None, errors, notes
    check = rv.first_contact_check(geometry, d_rrp, d_rp, stage2_error_ranges(final), settings.kn)
    window = settings.upper_limit - settings.lower_limit
    if not math.isfinite(window):
        window = check.linear_max - check.linear_min
    threshold = MATERIAL_SHARE * window
    corner = (f"d_rrp + errors = {check.corner['equidistant']:.4g} mm, d_rp + errors = "
              f"{check.corner['shift']:.4g} mm, eccentricity error "
              f"{check.corner['eccentricity']:+.4g} mm")
    if check.interferes:
        notes.append(f"stage 2: within the error bands the cycloid tip or root can interfere: at "
                     f"{corner} the first-contact model interferes (d_rrp - d_rp - |de| < 0), "
                     f"while the linear model gives {_arcmin(check.linear_at_corner)} arcmin. The "
                     "worst case, RSS, Monte Carlo and exact results use the linear model and do "
                     "not show it; tighten the modification errors or open d_rrp - d_rp "
                     "(docs/model.md 3.4).")
    elif check.largest_gap > threshold:
        share = f" ({check.largest_gap / window:.1%} of the window)" if window > 0 else ""
        notes.append(f"stage 2: the linear model overstates stage 2 by up to "
                     f"{_arcmin(check.largest_gap)} arcmin within the error bands{share}: at "
                     f"{corner} it gives {_arcmin(check.linear_at_corner)} arcmin, the "
                     f"first-contact model {_arcmin(check.first_contact_at_corner)}, because the "
                     "contact moves with the errors. The smallest stage 2 over the bands is "
                     f"{_arcmin(check.first_contact_min)} arcmin by first contact against "
                     f"{_arcmin(check.linear_min)} linear; the worst case, RSS, Monte Carlo and "
                     "exact results use the linear model (docs/model.md 3.4).")
    return check, errors, notes


def _shift_warnings(shift_sides: ShiftSides, settings, allocation,
                    submitted: SideResult) -> list[str]:
    reported = shift_sides.side(shift_sides.reported)
    other = next(s for s in shift_sides.sides if s.side != shift_sides.reported)
    rows = ", ".join(shift_sides.rows)


    def figures(side: SideResult) -> str:
        parts = []
        if side.simulated_yield is not None:
            parts.append(f"Monte Carlo yield {percent(side.simulated_yield)}")
        if side.exact is not None:
            parts.append(f"exact yield {percent(side.exact.yield_)}")
        parts.append(f"Cpk {side.evaluation.statistical['cpk']:.4g}")
        return ", ".join(parts)

    why = {"tie": "the two sides give the same results; the side toward higher output is shown",
           "monte-carlo": "the lower Monte Carlo yield", "exact": "the lower exact yield",
           "cpk": "the lower Cpk", "predicted-yield": "the lower predicted yield"}[shift_sides.basis]
    notes = [f"the mean shift direction of {len(shift_sides.rows)} row(s) is unknown ({rows}: "
             "normal with Cp and Cpk < Cp, no Shift given): both directions were evaluated and "
             f"the results are for the shifts {reported.label} ({why}): {figures(reported)}; "
             f"{other.label}: {figures(other)}. Give each row's Shift (up or down) to settle it "
             "(docs/model.md 6.6)."]
    if (allocation is not None and allocation.status == "optimal"
            and shift_sides.allocation_side != shift_sides.reported):
        allocated_on = shift_sides.side(shift_sides.allocation_side).label
        notes.append(f"the allocation was made with the unknown shifts {allocated_on} (the "
                     "statistically worse side on the workbook bands); with them "
                     f"{reported.label}, reported here, the allocated bands give "
                     f"{figures(reported)}, predicted yield "
                     f"{percent(reported.evaluation.statistical['predicted_yield'])} against the "
                     f"target {percent(settings.yield_target)}.")
    if submitted.side != shift_sides.reported:
        notes.append(f"the verdict of the workbook bands as submitted is judged with the unknown "
                     f"shifts {submitted.label}, their worse side ({figures(submitted)}); the "
                     f"workbook bands' statistics shown are with the shifts {reported.label}, "
                     "the side the allocated bands are reported on.")
    return notes


def _optimise_profile(project: Project):
    """The profile optimiser on the sheet's target (a constant or the Profile target sheet)."""
    settings = project.settings
    geometry = project.geometry()
    options = dict(min_backlash=settings.min_modification_backlash)
    if project.profile_target:
        options["phi"] = [math.radians(phi) for phi, _ in project.profile_target]
        options["target_clearance"] = [target for _, target in project.profile_target]
    else:
        options["target_clearance"] = settings.profile_target
        options["points"] = settings.profile_points
    comparison = paper_comparison(geometry, **options)
    return comparison.optimum, comparison  # the comparison solves the same problem first
