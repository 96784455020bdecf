"""One allocation for several outputs: every window met at once.

The shared rows (tolalloc.outputs) are free where they are not locked, their envelope is wider
than zero and at least one output uses them (a_kj != 0 for some k); each free row gets a band
[l_j, u_j] inside its envelope, no narrower than its min width. Output k, with c = (l + u) / 2,
w = u - l and the fixed rows' constants:

* worst case: min_k = fixed_min_k + sum_j a_kj (n_j + c_j) - sum_j |a_kj| w_j / 2 >= L_k and
  max_k = fixed_max_k + sum_j a_kj (n_j + c_j) + sum_j |a_kj| w_j / 2 <= U_k (linear);
* statistical: mean_k -+ z_k sigma_k inside [L_k, U_k], mean_k = fixed_mean_k + sum_j a_kj
  (n_j + l_j + h_j w_j), sigma_k = ||F^T v_k||, v_kj = a_kj sigma_j (sigma_j = f_j w_j on a
  free row, its band's sigma on a fixed one), F F^T = R the rows' correlation
  (:func:`tolalloc.distributions.copula_factor`; F = I for independent rows): one second-order
  cone per output. z_k from the output's own yield target (:func:`~.problem.coverage_factor`),
  so each output alone meets its target; the joint yield is reported separately
  (tolalloc.outputs.joint_yield).

RV outputs (``Output.stage``: a stage of the rv-reducer model's staged stack, or its total):
stage 1's root-term rows are fixed, as in the allocation of one output (``prepare``), and
the root term's exact worst-case range, mean and variance
(:func:`~.problem.fixed_constants` on the root rows alone) are constants of the outputs
that hold it (stage 1, the total); a stage output's sensitivities are its stage's rows' (0
elsewhere), so each output stays linear in the free rows. The staggered assembly is in no
allocation.

Methods: ``least-cost`` minimises sum_j C_j(w_j) (the single output's cost models,
:func:`~.conic.cost_objective`); the positions the cost leaves open are then fixed by a second
solve of the same statement (``place``): the widths held, sum_j G_j^2 (c_j - c0_j)^2 minimised
(for one output the single-output placement's sum a_j^2 (c_j - c0_j)^2).
``min-change`` minimises sum_j G_j^2 ((l_j - l0_j)^2 + (u_j - u0_j)^2) with G_j^2 = sum_k
(a_kj / W_k)^2 (W_k the output's window width), which for one output is the single-output
min-change's sum (a_j (l - l0))^2 + (a_j (u - u0))^2 up to a constant factor.
``centering`` keeps the widths and maximises the smallest margin relative to its window,
min_k min(lower margin_k, upper margin_k) / W_k (the ``feasibility`` LP at the current widths;
for one output the single-output centering), then places the bands closest to the current
centres without giving up that margin (``place``).

Feasibility, decided first: shrinking a band about its mean widens no output, so the windows
can all be met if and only if they can with every free row at its min width, where every
constraint is linear in the centres (the sigmas are constants). That LP (``feasibility``)
maximises the smallest relative margin t (each output's margins divided by its window width
W_k); t < 0 is infeasible, and the message names, per output, its best margins there, whether
it binds (its margin equals t) and whether it could be met alone (the single-output check,
:func:`~.diagnostics.window_message`, with its binding rows), and the rows that the binding
outputs share at an envelope end.

Every statement (feasibility, least-cost, min-change, place) is built by :func:`build` in
scaled variables l = envelope_lower + s lambda, u = envelope_lower + s upsilon (s the current
width, the envelope's where that is 0), each output's constraints divided by W_k; solved by
Clarabel (OSQP first for the worst-case min-change, a QP), Clarabel relaxed
and SCS in turn, the status checked and every solution verified with numpy (:func:`check`).
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..distributions import copula_factor, moments, normal_cdf
from ..errors import AllocationError, InputError
from ..outputs import Output, check_linear, output_stack, shared_directions
from ..stack import Stack, stage_stack
from .conic import cost_objective, load_cvxpy
from .diagnostics import LISTED_ROWS, fmt, window_message
from .problem import (ROOT_TERM_FIXED, CostTable, coverage_factor, fixed_constants, prepare,
                      window_size)
from .result import CRITERIA, AllocatedRow, AllocationResult
from .solve import (CLARABEL_OPTIONS, OSQP_OPTIONS, SOLVER_MARGIN, SolverFailure,
                    _CLARABEL_RELAXED, _SCS_OPTIONS, solve_statement)
from .verify import VERIFY_TOLERANCE

JOINT_METHODS = ("least-cost", "min-change", "centering")
#: a relative margin (of the output's window width) within which an output counts as binding
BINDING_TOLERANCE = 1e-6


@dataclass(frozen=True)
class OutputAchieved:
    """One output after a joint allocation (or at the feasibility LP's best when infeasible).

    worst_case_min, worst_case_max, mean, sigma, lower_margin, upper_margin : [output unit]
    (margins of the criterion's range: worst case, or mean -+ z sigma); binds : its margin is
    the smallest (infeasible) or zero (optimal); alone : the single-output check's message
    when this output cannot be met even alone, else ''
    """

    name: str
    worst_case_min: float
    worst_case_max: float
    mean: float
    sigma: float
    lower_margin: float
    upper_margin: float
    binds: bool
    alone: str = ""


@dataclass(frozen=True)
class JointAllocation:
    """What :func:`allocate_outputs` found: status 'optimal' | 'infeasible', the total cost
    (None when infeasible), the message, every row (old bands kept when infeasible), each
    output's numbers, the solver that answered and what earlier ones said."""

    method: str
    criterion: str
    status: str
    cost: float | None
    message: str
    rows: tuple[AllocatedRow, ...]
    outputs: tuple[OutputAchieved, ...]
    solver: str
    attempts: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        """The ``outputs.allocation`` object of the run document (bands in mm)."""
        return {"method": self.method, "criterion": self.criterion, "status": self.status,
                "cost": self.cost, "message": self.message, "solver": self.solver,
                "attempts": list(self.attempts),
                "rows": [{"id": r.id, "lower": r.lower, "upper": r.upper, "width": r.width,
                          "locked": r.locked, "at_limit": r.at_limit, "kept": r.kept,
                          "old_lower": r.old_lower, "old_upper": r.old_upper, "cost": r.cost,
                          "reason": r.reason or None} for r in self.rows],
                "outputs": [dataclasses.asdict(o) | {"alone": o.alone or None}
                            for o in self.outputs]}

    def for_output(self, index: int, lower_limit: float, upper_limit: float,
                   ids: Sequence[str] | None = None) -> AllocationResult:
        """This allocation as output ``index`` alone sees it (its window ``lower_limit`` ..
        ``upper_limit``), the allocation its own single-output run reports: the same bands,
        that output's stack numbers and margins, its predicted yield the normal approximation
        Phi((U - mean) / sigma) - Phi((L - mean) / sigma) as a single output's. ``ids``: the
        rows of that output's own stack, in its order (an RV stage output's run has its
        stage's rows only), each row's band found by its ID; None: every row."""
        achieved = {}
        if self.status == "optimal":
            own = self.outputs[index]
            mean, sigma = own.mean, own.sigma
            inside = ((1.0 if lower_limit <= mean <= upper_limit else 0.0) if sigma <= 0 else
                      normal_cdf((upper_limit - mean) / sigma)
                      - normal_cdf((lower_limit - mean) / sigma))
            achieved = dict(worst_case_min=own.worst_case_min, worst_case_max=own.worst_case_max,
                            mean=mean, sigma=sigma, predicted_yield=float(inside),
                            lower_margin=own.lower_margin, upper_margin=own.upper_margin)
        rows = self.rows
        if ids is not None:
            by_id = {r.id: r for r in self.rows}
            missing = [i for i in ids if i not in by_id]
            if missing:
                raise AllocationError(f"the joint allocation has no row {', '.join(missing)}; "
                                      "allocate this stack first.")
            rows = tuple(by_id[i] for i in ids)
        return AllocationResult(self.method, self.criterion, self.status, self.cost,
                                f"The joint allocation of every output: {self.message}",
                                rows, achieved, self.solver, self.attempts)

    def allocated_stack(self, stack: Stack) -> Stack:
        """The shared stack with the allocated bands."""
        if self.status != "optimal":
            raise AllocationError(f"the joint {self.method} allocation is {self.status}; there "
                                  "are no allocated bands to apply.")
        if [r.id for r in self.rows] != stack.ids:
            raise AllocationError("the joint allocation belongs to another stack (its row IDs "
                                  "differ); allocate this stack first.")
        rows = tuple(c if (c.lower, c.upper) == (r.lower, r.upper) else
                     dataclasses.replace(c, lower=r.lower, upper=r.upper)
                     for c, r in zip(stack.contributors, self.rows))
        return dataclasses.replace(stack, contributors=rows)


@dataclass
class JointProblem:
    """The data of a joint allocation (lengths in mm, outputs in their units)."""

    stack: Stack
    outputs: tuple[Output, ...]
    criterion: str
    free: np.ndarray
    fixed: dict              # row -> (at_limit, reason)
    a: np.ndarray            # (K, n) all rows
    z: np.ndarray            # (K,)
    lower: np.ndarray        # (K,) window
    upper: np.ndarray
    size: np.ndarray         # (K,) W_k (the larger finite limit for a one-sided window)
    lower0: np.ndarray       # (n,) current bands, envelopes, min widths, scales  [mm]
    upper0: np.ndarray
    envelope_lower: np.ndarray
    envelope_upper: np.ndarray
    min_width: np.ndarray
    scale: np.ndarray
    sigma_factor: np.ndarray  # (n,) sigma per unit width
    mean_factor: np.ndarray   # (n,) mean above the lower end per unit width
    factor: np.ndarray | None  # F (n, n), None for independent rows
    #: (K,) the RV stage-1 root term's exact worst-case min, max, mean  [output unit] and
    #: variance  [output unit^2] in each output that holds it (stage 1, total), 0 elsewhere
    root_min: np.ndarray
    root_max: np.ndarray
    root_mean: np.ndarray
    root_var: np.ndarray

    def evaluate(self, lower: np.ndarray, upper: np.ndarray) -> list[dict]:
        """Each output's worst case, mean, sigma and margins for these bands (all rows)  [numpy]."""
        nominal = self.stack.nominal_vector()
        width = upper - lower
        found = []
        for k, o in enumerate(self.outputs):
            a = self.a[k]
            ends = a * (nominal + lower), a * (nominal + upper)
            low = o.offset + float(np.sum(np.minimum(*ends))) + self.root_min[k]
            high = o.offset + float(np.sum(np.maximum(*ends))) + self.root_max[k]
            mean = (o.offset + float(a @ (nominal + lower + self.mean_factor * width))
                    + self.root_mean[k])
            v = a * self.sigma_factor * width
            sigma = math.sqrt(float(np.linalg.norm(v if self.factor is None
                                                   else self.factor.T @ v)) ** 2
                              + self.root_var[k])
            if self.criterion == "worst-case":
                out_low, out_high = low, high
            else:
                out_low, out_high = mean - self.z[k] * sigma, mean + self.z[k] * sigma
            found.append(dict(worst_case_min=low, worst_case_max=high, mean=mean, sigma=sigma,
                              lower_margin=out_low - o.lower_limit,
                              upper_margin=o.upper_limit - out_high))
        return found


def prepare_joint(stack: Stack, outputs: Sequence[Output], criterion: str) -> JointProblem:
    """The joint problem's data (module docstring); InputError for a stack it cannot take.

    RV outputs (``Output.stage``, tolalloc.project.shared_outputs): the rows of stage 1's root
    term are fixed, as in the allocation of one output (tolalloc.allocation.problem.prepare),
    and the root term's exact worst case, mean and variance (:func:`~.problem.fixed_constants`
    on the root rows alone) are constants of the outputs that hold it (stage 1 and the total);
    every other row enters an output with its linear sensitivity there (0 outside its stage)."""
    check_linear(stack, outputs, use="allocation")
    if criterion not in CRITERIA:
        raise InputError([f"Settings criterion: unknown criterion {criterion!r}; use one of "
                          f"{', '.join(CRITERIA)}."])
    problems = []
    for o in outputs:
        if criterion == "statistical" and not 0.0 < o.yield_target < 1.0:
            problems.append(f"output {o.name}: yield target {o.yield_target:g} is not a fraction "
                            "between 0 and 1 (exclusive)")
    if problems:
        raise InputError(problems)
    a = np.array([np.asarray(o.sensitivities, dtype=float) for o in outputs])
    rows = stack.contributors
    lower0 = np.array([c.lower for c in rows], dtype=float)
    upper0 = np.array([c.upper for c in rows], dtype=float)
    env_low = np.array([c.lower if c.envelope_lower is None else c.envelope_lower for c in rows])
    env_high = np.array([c.upper if c.envelope_upper is None else c.envelope_upper for c in rows])
    min_width = np.array([c.min_width or 0.0 for c in rows], dtype=float)
    fixed = {}
    root = set(stack.root_rows.tolist())
    for j, c in enumerate(rows):
        if j in root:
            fixed[j] = ROOT_TERM_FIXED
        elif c.locked:
            fixed[j] = ("locked", "locked by the user")
        elif not np.any(a[:, j] != 0):
            fixed[j] = ("zero-sensitivity", "zero sensitivity in every output")
        elif env_high[j] <= env_low[j]:
            fixed[j] = ("fixed-envelope", "its envelope has zero width")
    free = np.array([j for j in range(len(rows)) if j not in fixed], dtype=int)
    width0 = upper0 - lower0
    scale = np.where(width0 > 0, width0, env_high - env_low)
    scale = np.where(scale > 0, scale, 1.0)
    direction = shared_directions(stack, outputs)
    unit = [moments(c.distribution, 0.0, 1.0, c.cp, c.cpk, float(d))
            for c, d in zip(rows, direction)]
    z = np.array([coverage_factor(o.yield_target, math.isfinite(o.lower_limit)
                                  and math.isfinite(o.upper_limit))
                  if criterion == "statistical" else 0.0 for o in outputs])
    factor = None if stack.correlation is None else copula_factor(stack.correlation)
    # the root term alone (no base: each output's offset is its own), by tolalloc.stack
    held = np.array([bool(root) and o.stage in ("total", stack.root_stage) for o in outputs])
    constants = np.zeros((4, len(outputs)))
    if held.any():
        low, high, mean, variances, _ = fixed_constants(dataclasses.replace(stack, base={}),
                                                        sorted(root))
        constants[:, held] = np.array([[low], [high], [mean], [sum(variances.values())]])
    return JointProblem(stack, tuple(outputs), criterion, free, fixed, a, z,
                        np.array([o.lower_limit for o in outputs], dtype=float),
                        np.array([o.upper_limit for o in outputs], dtype=float),
                        np.array([window_size(o.lower_limit, o.upper_limit) for o in outputs]),
                        lower0, upper0, env_low, env_high, min_width, scale,
                        np.array([m.sigma for m in unit]), np.array([m.mean for m in unit]), factor,
                        *constants)


def build(problem: JointProblem, mode: str, margin: float = 0.0, widths: np.ndarray | None = None):
    """The cvxpy statement of one joint solve (module docstring), and ``bands()`` giving the
    free rows' (lower, upper)  [mm] from its solution.

    mode : 'least-cost', 'min-change', 'place' (``widths`` of the free rows held) or
        'feasibility' (every free row at its min width, or at ``widths``; maximise the
        smallest relative margin t, returned by ``bands`` as a third value)
    margin : [1] relative to each W_k, moves every limit inward
    """
    cp = load_cvxpy()
    free = problem.free
    m = free.size
    s = problem.scale[free]
    env_low = problem.envelope_lower[free]
    room = (problem.envelope_upper[free] - env_low) / s
    lam, ups = cp.Variable(m, name="lower"), cp.Variable(m, name="upper")
    width = ups - lam
    constraints = [lam >= 0, ups <= room]
    t = None
    if mode == "feasibility":
        held = problem.min_width[free] if widths is None else widths
        constraints.append(width == held / s)
        t = cp.Variable(name="margin")
        constraints.append(t <= 1.0)
    elif mode == "place":
        constraints.append(width == widths / s)
    else:
        constraints.append(width >= problem.min_width[free] / s)
    nominal = problem.stack.nominal_vector()
    fixed_rows = np.array(sorted(problem.fixed), dtype=int)
    fl, fu = problem.lower0[fixed_rows], problem.upper0[fixed_rows]
    for k, o in enumerate(problem.outputs):
        a_all = problem.a[k]
        a, af = a_all[free], a_all[fixed_rows]
        W = problem.size[k]
        g = a * s / W
        ends = af * (nominal[fixed_rows] + fl), af * (nominal[fixed_rows] + fu)
        base = o.offset + float(a @ (nominal[free] + env_low))  # every free row at l = env_low
        if problem.criterion == "worst-case":
            low = (base + float(np.sum(np.minimum(*ends))) + problem.root_min[k]) / W \
                + g @ lam + np.minimum(g, 0.0) @ width
            high = (base + float(np.sum(np.maximum(*ends))) + problem.root_max[k]) / W \
                + g @ lam + np.maximum(g, 0.0) @ width
        else:
            fixed_mean = float(af @ (nominal[fixed_rows] + fl
                                     + problem.mean_factor[fixed_rows] * (fu - fl))
                               ) + problem.root_mean[k]
            mean = (base + fixed_mean) / W + g @ lam + (g * problem.mean_factor[free]) @ width
            v_fixed = np.zeros(len(nominal))
            v_fixed[fixed_rows] = af * problem.sigma_factor[fixed_rows] * (fu - fl) / W
            # the root term's rows are independent of every other (tolalloc.project
            # .build_stack): its sigma one more entry of the norm
            if problem.factor is None:
                spread = cp.multiply(g * problem.sigma_factor[free], width)
                rest = math.sqrt(float(np.linalg.norm(v_fixed)) ** 2 + problem.root_var[k] / W ** 2)
                if rest > 0:
                    spread = cp.hstack([spread, np.array([rest])])
            else:
                scatter = np.zeros((len(nominal), m))
                scatter[free, np.arange(m)] = g * problem.sigma_factor[free]
                spread = problem.factor.T @ v_fixed + (problem.factor.T @ scatter) @ width
                if problem.root_var[k] > 0:
                    spread = cp.hstack([spread, np.array([math.sqrt(problem.root_var[k]) / W])])
            sigma = cp.norm(spread, 2)
            low, high = mean - problem.z[k] * sigma, mean + problem.z[k] * sigma
        shift = margin if t is None else t
        if math.isfinite(o.lower_limit):
            constraints.append(low - o.lower_limit / W >= shift)
        if math.isfinite(o.upper_limit):
            constraints.append(o.upper_limit / W - high >= shift)
    lam0 = (problem.lower0[free] - env_low) / s
    ups0 = (problem.upper0[free] - env_low) / s
    weight = s * np.sqrt(np.sum((problem.a[:, free] / problem.size[:, None]) ** 2, axis=0))
    weight = weight / (float(np.sqrt(np.mean(weight ** 2))) or 1.0)
    if mode == "feasibility":
        objective = cp.Maximize(t)
    elif mode == "least-cost":
        objective = cp.Minimize(cost_objective([problem.stack.contributors[j] for j in free],
                                               s, width))
    elif mode == "place":
        objective = cp.Minimize(cp.sum_squares(cp.multiply(weight, lam + ups - lam0 - ups0)))
    else:
        objective = cp.Minimize(cp.sum_squares(cp.multiply(weight, lam - lam0))
                                + cp.sum_squares(cp.multiply(weight, ups - ups0)))

    def bands():
        lower, upper = env_low + s * lam.value, env_low + s * ups.value
        if mode == "feasibility":
            return lower, upper, float(t.value)
        return lower, upper

    return cp.Problem(objective, constraints), bands


def _plan(problem: JointProblem, mode: str) -> list[tuple[str, str, dict, float]]:
    plan = [("CLARABEL", "CLARABEL", CLARABEL_OPTIONS, SOLVER_MARGIN),
            ("CLARABEL relaxed", "CLARABEL", _CLARABEL_RELAXED, 3e-8),
            ("SCS", "SCS", _SCS_OPTIONS, 3e-8)]
    # OSQP first for the worst-case min-change QP, as the single output (tolalloc.allocation
    # .solve); the placement goes to Clarabel, whose interior point stays inside the windows
    if mode == "min-change" and problem.criterion == "worst-case":
        plan.insert(0, ("OSQP", "OSQP", OSQP_OPTIONS, SOLVER_MARGIN))
    if mode == "place":  # a refinement: Clarabel only (its caller keeps the solution without it)
        plan = plan[:2]
    return plan


def _run(problem: JointProblem, mode: str, solver: str, options: dict, margin: float,
         widths: np.ndarray | None = None):
    """One solve (tolalloc.allocation.solve.solve_statement); its bands and cvxpy's status, or
    SolverFailure (the solver's own status word kept)."""
    statement, bands = build(problem, mode, margin, widths)
    found, status, _ = solve_statement(statement, bands, solver, options)
    return found, status


def check(problem: JointProblem, lower: np.ndarray, upper: np.ndarray,
          widths: np.ndarray | None = None) -> tuple[list[str], list[dict]]:
    """The numpy verification of all rows' bands: envelopes, min widths (or the held widths)
    and every output's window. Returns (problems, each output's numbers)."""
    problems = []
    tolerance = VERIFY_TOLERANCE * problem.scale
    ids = problem.stack.ids
    width = upper - lower
    for j in problem.free:
        if lower[j] < problem.envelope_lower[j] - tolerance[j]:
            problems.append(f"row '{ids[j]}' lower {lower[j]:.9g} below its envelope")
        if upper[j] > problem.envelope_upper[j] + tolerance[j]:
            problems.append(f"row '{ids[j]}' upper {upper[j]:.9g} above its envelope")
        if width[j] < problem.min_width[j] - tolerance[j]:
            problems.append(f"row '{ids[j]}' width {width[j]:.9g} below its min width")
    if widths is not None:
        moved = np.abs(width[problem.free] - widths) > tolerance[problem.free]
        problems += [f"row '{ids[j]}' width changed in placement" for j in problem.free[moved]]
    found = problem.evaluate(lower, upper)
    for k, (o, f) in enumerate(zip(problem.outputs, found)):
        slack = VERIFY_TOLERANCE * problem.size[k]
        if f["lower_margin"] < -slack or f["upper_margin"] < -slack:
            problems.append(f"output {o.name} leaves its window [{o.lower_limit:g}, "
                            f"{o.upper_limit:g}] (margins {f['lower_margin']:.3g}, "
                            f"{f['upper_margin']:.3g})")
    return problems[:LISTED_ROWS * 2], found


def _solve(problem: JointProblem, mode: str, widths: np.ndarray | None = None,
           floor: float = 0.0):
    """The first plan whose solution passes :func:`check` (feasibility: the first that solves);
    ``floor`` [1, of each window] is added to the plan's margin, or for ``place`` is the margin
    (a placement must not ask for more margin than the solution it refines has). Returns
    (lower, upper (all rows), t or None, label, status, said)."""
    said = []
    for label, solver, options, margin in _plan(problem, mode):
        try:
            used = 0.0 if mode == "feasibility" else floor if mode == "place" else margin + floor
            found, status = _run(problem, mode, solver, options, used, widths)
        except SolverFailure as failure:
            said.append(f"{label}: {failure}")
            continue
        lower, upper = problem.lower0.copy(), problem.upper0.copy()
        lower[problem.free] = np.maximum(found[0], problem.envelope_lower[problem.free])
        upper[problem.free] = np.minimum(found[1], problem.envelope_upper[problem.free])
        if mode == "feasibility":
            return lower, upper, found[2], label, status, tuple(said)
        problems, _ = check(problem, lower, upper, widths)
        if problems:
            said.append(f"{label} (status {status}) failed verification: {'; '.join(problems)}")
            continue
        return lower, upper, None, label, status, tuple(said)
    raise AllocationError(f"the joint {mode} solve failed: {'. '.join(said)}. This is a "
                          "numerical failure; report it with the workbook.")


def _alone(problem: JointProblem, k: int, widths_fixed: bool = False) -> str:
    """The single-output check of output k alone, at the min widths or (``widths_fixed``) the
    current ones ('' when it can be met, or when the rows are correlated and the
    single-output statistics, which take them independent, do not apply)."""
    o = problem.outputs[k]
    if problem.criterion == "statistical" and problem.factor is not None:
        return ""
    own = (output_stack(problem.stack, o) if o.stage is None
           else stage_stack(problem.stack, o.stage))
    single = prepare(own, o.lower_limit, o.upper_limit, problem.criterion, o.yield_target)
    if widths_fixed:
        found = window_message(single, single.upper0 - single.lower0, False,
                               "the band widths fixed", "width fixed")
    else:
        found = window_message(single, single.min_width, False,
                               "every free row at its minimum width", "min-width")
    return "" if found is None else found[0]


def _rows(problem: JointProblem, lower, upper, infeasible_labels: dict | None = None):
    costs = CostTable.of(problem.stack.contributors).costs(upper - lower)
    rows = []
    tolerance = 1e-6 * problem.scale
    for j, c in enumerate(problem.stack.contributors):
        if j in problem.fixed:
            at_limit, reason, kept = *problem.fixed[j], True
        elif infeasible_labels is not None:
            at_limit, reason, kept = infeasible_labels.get(j, ""), "", False
        else:
            kept, reason = False, ""
            near = tolerance[j]
            at_limit = ("min-width" if upper[j] - lower[j] <= problem.min_width[j] + near
                        else "envelope-lower" if lower[j] <= problem.envelope_lower[j] + near
                        else "envelope-upper" if upper[j] >= problem.envelope_upper[j] - near
                        else "")
        cost = float(costs[j]) if infeasible_labels is None and math.isfinite(costs[j]) else None
        rows.append(AllocatedRow(c.id, c.lower, c.upper, float(lower[j]), float(upper[j]),
                                 float(upper[j] - lower[j]), c.locked, at_limit, cost, reason,
                                 kept))
    return tuple(rows)


def _achieved(problem: JointProblem, found: list[dict], binds: list[bool],
              alone: Sequence[str] = ()) -> tuple[OutputAchieved, ...]:
    alone = list(alone) or [""] * len(found)
    return tuple(OutputAchieved(o.name, f["worst_case_min"], f["worst_case_max"], f["mean"],
                                f["sigma"], f["lower_margin"], f["upper_margin"], b, msg)
                 for o, f, b, msg in zip(problem.outputs, found, binds, alone))


def allocate_outputs(stack: Stack, outputs: Sequence[Output], *, method: str,
                     criterion: str = "worst-case") -> JointAllocation:
    """Allocate the shared rows so that every output meets its window (module docstring):
    linear outputs and the rv-reducer model's stages and total (``Output.stage``, stage 1's
    root-term rows fixed: :func:`prepare_joint`); formula outputs are allocated through this
    by tolalloc.formula_model.allocate_outputs, re-linearised on the formulas.

    Returns a JointAllocation, status 'infeasible' (never raised) when the process limits
    cannot meet all windows at once; InputError for bad settings, AllocationError when every
    solver failed or failed the numpy check.
    """
    if method not in JOINT_METHODS:
        raise InputError([f"Settings method: the allocation of several outputs takes one of "
                          f"{', '.join(JOINT_METHODS)}, not {method!r}."])
    problem = prepare_joint(stack, outputs, criterion)
    tight = problem.free[problem.min_width[problem.free]
                         > (problem.envelope_upper - problem.envelope_lower)[problem.free]]
    if tight.size:
        rows = [problem.stack.contributors[j] for j in tight]
        raise InputError([f"{'Contributors row ' + str(c.row) if c.row is not None else 'row'} "
                          f"({c.id}): the min width {fmt(c.min_width)} mm does not fit the "
                          f"envelope [{fmt(problem.envelope_lower[j])}, "
                          f"{fmt(problem.envelope_upper[j])}] mm; widen the envelope or lower "
                          "the min width." for c, j in zip(rows, tight)])
    if problem.free.size == 0:
        found = problem.evaluate(problem.lower0, problem.upper0)
        ok = all(f["lower_margin"] >= 0 and f["upper_margin"] >= 0 for f in found)
        return JointAllocation(method, criterion, "optimal" if ok else "infeasible", None,
                               "no free row: every row is locked, fixed or unused",
                               _rows(problem, problem.lower0, problem.upper0),
                               _achieved(problem, found, [False] * len(found)), "none")
    current = (problem.upper0 - problem.lower0)[problem.free]
    held = current if method == "centering" else None
    lower, upper, t, solver, status, said = _solve(problem, "feasibility", held)
    if t < -BINDING_TOLERANCE:
        return _infeasible(problem, method, lower, upper, t)
    if method == "centering":  # the max-min placement, then the one closest to the current
        lower, upper, _, placed_by, status, placed_said = _solve(
            problem, "place", current, t - 1e-7 * max(1.0, abs(t)))  # not less margin
        attempts = list(said) + [f"place: {text}" for text in placed_said]
        solver = f"{solver}, placed by {placed_by}"
    else:
        lower, upper, _, solver, status, said = _solve(problem, method)
        attempts = list(said)
    if method == "least-cost":
        widths = (upper - lower)[problem.free]
        try:
            lower, upper, _, placed_by, _, placed_said = _solve(problem, "place", widths,
                                                                0.5 * SOLVER_MARGIN)
            solver = f"{solver}, placed by {placed_by}"
        except AllocationError as failure:  # the least-cost positions stand (verified)
            placed_said = (f"{failure}; the positions of the least-cost solve are kept",)
        attempts += [f"place: {text}" for text in placed_said]
    _, found = check(problem, lower, upper)
    binds = [bool(min(f["lower_margin"], f["upper_margin"]) <= 1e-5 * problem.size[k])
             for k, f in enumerate(found)]
    rows = _rows(problem, lower, upper)
    total = float(sum(r.cost for r in rows if r.cost is not None))
    names = [o.name for o, b in zip(problem.outputs, binds) if b]
    if method == "centering":
        relative = [min(f["lower_margin"], f["upper_margin"]) / problem.size[k]
                    for k, f in enumerate(found)]
        binds = [bool(r <= t + 1e-6 * max(1.0, abs(t))) for r in relative]
        names = [o.name for o, b in zip(problem.outputs, binds) if b]
        message = (f"centering ({criterion}) keeps the widths and places the bands so that the "
                   f"smallest margin, relative to its window, is largest: {t:.6g} of the window "
                   f"for {', '.join(names)}; {len(problem.fixed)} rows kept.")
        return JointAllocation(method, criterion, "optimal", total, message, rows,
                               _achieved(problem, found, binds), solver, tuple(attempts))
    message = (f"{method} allocation ({criterion}) meets all {len(found)} windows; "
               f"binding: {', '.join(names) or 'none'}. Cost {fmt(total)}; "
               f"{sum(1 for r in rows if not r.kept and r.at_limit)} of {problem.free.size} free "
               f"rows at a limit, {len(problem.fixed)} kept.")
    if status != "optimal":
        message += f" The solver reported '{status}'; the result passed the numpy check."
    return JointAllocation(method, criterion, "optimal", total, message, rows,
                           _achieved(problem, found, binds), solver, tuple(attempts))


def _infeasible(problem: JointProblem, method: str, lower, upper, t: float) -> JointAllocation:
    """The per-output explanation at the feasibility LP's best placement (module docstring)."""
    found = problem.evaluate(lower, upper)
    relative = [min(f["lower_margin"], f["upper_margin"]) / problem.size[k]
                for k, f in enumerate(found)]
    binds = [bool(r <= t + 1e-6 * max(1.0, abs(t))) for r in relative]
    alone = [_alone(problem, k, method == "centering") for k in range(len(found))]
    # the free rows the binding outputs use that the LP pushed to an envelope end
    tolerance = 1e-6 * problem.scale
    used = np.any(problem.a[np.array(binds)] != 0, axis=0)
    labels = {}
    for j in problem.free:
        if not used[j]:
            continue
        if lower[j] <= problem.envelope_lower[j] + tolerance[j]:
            labels[j] = "envelope-lower"
        elif upper[j] >= problem.envelope_upper[j] - tolerance[j]:
            labels[j] = "envelope-upper"
    parts = []
    for o, f, b, msg in zip(problem.outputs, found, binds, alone):
        text = (f"{o.name} [{fmt(o.lower_limit)}, {fmt(o.upper_limit)}] {o.unit}: at best lower "
                f"margin {fmt(f['lower_margin'])}, upper margin {fmt(f['upper_margin'])} {o.unit}"
                + (" (binds)" if b else ""))
        parts.append(text + (f"; alone: {msg}" if msg else "; it can be met alone" if b else ""))
    shared = np.count_nonzero(problem.a[np.array(binds)] != 0, axis=0) > 1
    named = [j for j in problem.free if shared[j] or j in labels]

    def label(j):
        return ", ".join((["shared"] if shared[j] else []) + ([labels[j]] if j in labels else []))
    ids = [f"{problem.stack.ids[j]} ({label(j)})" for j in named]
    listed = ", ".join(ids[:LISTED_ROWS]) + (f" and {len(ids) - LISTED_ROWS} more"
                                             if len(ids) > LISTED_ROWS else "")
    process = ("the band widths fixed" if method == "centering"
               else "every free row at its minimum width")
    message = (f"Infeasible: with {process} the windows cannot all be met at once; the "
               f"placement that keeps the smallest margin largest gives "
               f"{'; '.join(parts)}. Binding rows (shared by the binding outputs or at an "
               f"envelope end): {listed or 'none'}.")
    if not any(alone):
        message += (" Every output can be met alone: the outputs pull the shared rows apart; "
                    "widen the windows or the envelopes, or lower the min widths.")
    return JointAllocation(method, problem.criterion, "infeasible", None, message,
                           _rows(problem, problem.lower0, problem.upper0, labels),
                           _achieved(problem, found, binds, alone), "")
