"""The pass / fail / at-risk verdicts of a run, with the sentence that says why.

One rule, used by the human summary, the JSON document (``verdict``, ``allocated_verdict``),
the Summary sheet and the reports. A verdict judges the distribution of the output of one
set of bands: its worst case, its statistical range and its yield. A run has two:

* :func:`judge`, the **design as submitted** (the workbook's bands): what the parts drawn
  today would give. It leads every output.
* :func:`judge_allocated`, the **allocated** bands, where an allocation was asked for: what
  adopting the allocation would change (``None`` without one).

For one set of bands, in this order:

1. (allocated only) An allocation found infeasible: **fail** (the window cannot be met
   within the process limits).
2. The worst case inside the window (no stagger): **pass**, every unit is inside.
3. Otherwise the yield decides, against ``yield_target``: the Monte Carlo yield (the staggered
   one when a stagger angle is set) with its 95 % interval: **pass** when the lower bound
   meets the target, **fail** when the upper bound is below it, **at-risk** when the interval
   straddles it. Without Monte Carlo, the exact yield: pass or fail.

The nominal output (every deviation zero, the basic sizes) is not the output's distribution:
bands offset from it (a housing +0.1/+0.2) move every unit away from it, so a nominal outside
the window is a note, never the verdict (and a re-centring action when the verdict fails).

``actions`` names what to do next: the rows that drive the output (their share of the
variance), the side that fails, and for a submitted design that does not pass, the allocated
bands when they do better. The verdict carries the figures it judged: ``worst_case``,
``statistical_range`` (RSS mean -+ k sigma), ``yield_`` with ``yield_ci95`` and
``yield_method``.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

from .formatting import contribution, fixed, percent

if TYPE_CHECKING:
    from .results import OutputsRunResult, RunResult

STATUSES = ("pass", "at-risk", "fail")
#: rows named in the actions
DRIVERS = 3
#: the verdict's ``bands``: the workbook's as submitted, or the allocation's
WORKBOOK, ALLOCATED = "workbook", "allocated"
_RANK = {status: rank for rank, status in enumerate(STATUSES)}


@dataclass(frozen=True)
class Verdict:
    """status : 'pass' | 'at-risk' | 'fail'; reason : one sentence; actions : what to do next;
    basis : what decided it ('allocation', 'worst-case', 'monte-carlo', 'exact');
    bands : 'workbook' (as submitted) or 'allocated'; notes : what the verdict does not judge
    but the engineer should know (a nominal outside the window); the figures judged (None
    where not computed): worst_case and statistical_range (min, max), yield_ and yield_ci95
    (the interval None for the exact method), yield_method ('monte-carlo',
    'staggered monte-carlo', 'exact')."""

    status: str
    reason: str
    basis: str
    bands: str
    yield_target: float
    actions: tuple[str, ...] = field(default_factory=tuple)
    notes: tuple[str, ...] = field(default_factory=tuple)
    worst_case: tuple[float, float] | None = None
    statistical_range: tuple[float, float] | None = None
    yield_: float | None = None
    yield_ci95: tuple[float, float] | None = None
    yield_method: str | None = None

    def to_dict(self) -> dict:
        def pair(ends):
            return None if ends is None else {"min": ends[0], "max": ends[1]}

        return {"status": self.status, "reason": self.reason, "basis": self.basis,
                "bands": self.bands, "yield_target": self.yield_target,
                "actions": list(self.actions), "notes": list(self.notes),
                "worst_case": pair(self.worst_case),
                "statistical_range": pair(self.statistical_range), "yield": self.yield_,
                "yield_ci95": None if self.yield_ci95 is None else list(self.yield_ci95),
                "yield_method": self.yield_method}

    @property
    def headline(self) -> str:
        """``'PASS: every unit ...'`` for the first line of a summary."""
        return f"{self.status.upper()}: {self.reason}"


def _drivers(stack, evaluation, mc) -> str:
    """The top rows by variance share (the simulated one where simulated), with their
    supplier where given."""
    suppliers = {c.id: c.supplier for c in stack.contributors}
    shares = (dict(mc.variance_share) if mc is not None
              else {r.id: r.variance_share for r in evaluation.rows})
    top = sorted(shares.items(), key=lambda item: -item[1])[:DRIVERS]
    return ", ".join(f"{name} ({contribution(share)}"
                     + (f", {suppliers[name]}" if suppliers.get(name) else "") + ")"
                     for name, share in top if share > 0)


def judge(result: RunResult) -> Verdict:
    """The verdict of the design as submitted: the workbook's bands (module docstring)."""
    allocated = judge_allocated(result)
    verdict = _judge_bands(result, WORKBOOK, result.stack, result.submitted_evaluation,
                           result.submitted_monte_carlo, result.submitted_exact)
    if (allocated is not None and verdict.status != "pass"
            and _RANK[allocated.status] < _RANK[verdict.status]):
        verdict = _with_action(verdict, "Adopt the allocated bands (the Allocation sheet): "
                               f"their verdict is {allocated.status.upper()}.")
    return verdict


def judge_allocated(result: RunResult) -> Verdict | None:
    """The verdict of the allocated bands, None when no allocation was asked for."""
    allocation = result.allocation
    if allocation is None:
        return None
    if allocation.status != "optimal":
        settings = result.project.settings
        window = f"[{settings.lower_limit:g}, {settings.upper_limit:g}] {result.stack.unit}"
        first = allocation.message.split(". ")[0].rstrip(".")
        return Verdict("fail", f"the {allocation.method} allocation cannot meet the window "
                       f"{window}: {first}.", "allocation", ALLOCATED, settings.yield_target,
                       ("Widen the window, relax the process limits (Min width, envelopes) or "
                        "unlock rows; the binding rows are listed on the Allocation sheet.",))
    return _judge_bands(result, ALLOCATED, result.allocated_stack, result.allocated_evaluation,
                        result.monte_carlo, result.exact)


def _with_action(verdict: Verdict, action: str) -> Verdict:
    return replace(verdict, actions=verdict.actions + (action,))


def _judge_bands(result: RunResult, bands: str, stack, evaluation, mc, exact) -> Verdict:
    """Rules 2 and 3 of the module docstring on one set of bands."""
    settings = result.project.settings
    target = settings.yield_target
    unit = stack.unit
    lower, upper = settings.lower_limit, settings.upper_limit
    window = f"[{lower:g}, {upper:g}] {unit}"
    which = "allocated bands" if bands == ALLOCATED else "workbook bands as submitted"
    wc_low, wc_high = evaluation.worst_case["total"]
    staggered = mc is not None and mc.stagger is not None
    sim = (mc.stagger if staggered else mc) if mc is not None else None
    figures = dict(worst_case=(wc_low, wc_high),
                   statistical_range=(evaluation.rss_min, evaluation.rss_max))
    if sim is not None:
        figures.update(yield_=sim.yield_, yield_ci95=tuple(sim.yield_ci95),
                       yield_method="staggered monte-carlo" if staggered else "monte-carlo")
    elif exact is not None:
        figures.update(yield_=exact.yield_, yield_method="exact")
    notes, recentre = [], ""
    nominal = evaluation.nominal["total"]
    if not lower <= nominal <= upper:
        side = "below the lower" if nominal < lower else "above the upper"
        notes.append(f"the nominal output {fixed(nominal)} {unit} (every deviation zero) is {side} "
                     f"limit of the window {window}; the bands are offset from it, and the "
                     f"verdict judges the output they give (worst case [{fixed(wc_low)}, "
                     f"{fixed(wc_high)}] {unit}), not the nominal.")
        recentre = ("Or re-centre the nominal design (the Nominal column, or the profile "
                    "modification for an RV reducer): it lies outside the window.")

    def verdict(status, reason, basis, *actions):
        if status != "pass":
            actions += (recentre,)
        return Verdict(status, reason, basis, bands, target, tuple(a for a in actions if a),
                       tuple(notes), **figures)

    if lower <= wc_low and wc_high <= upper and not staggered:
        return verdict("pass", f"every unit is inside the window {window}: the worst case of the "
                       f"{which} is [{fixed(wc_low)}, {fixed(wc_high)}] {unit}.", "worst-case")
    drivers = _drivers(stack, evaluation, mc)
    if sim is not None:
        low, high = sim.yield_ci95
        what = (f"the {'staggered ' if staggered else ''}Monte Carlo yield of the {which} "
                + (f"is at least {percent(low)} (no failure in {mc.samples:,} samples)"
                   if sim.successes == sim.samples else
                   f"is {percent(sim.yield_)} (95 % CI {percent(low)} .. {percent(high)})"))
        side = _failing_side(sim.below_lower, sim.above_upper,
                             getattr(sim, "over_max_preload", 0.0))
        if low >= target:
            return verdict("pass", f"{what}, which meets the yield target {percent(target)}.",
                           "monte-carlo")
        if high < target:
            return verdict("fail", f"{what}, below the yield target {percent(target)}{side}.",
                           "monte-carlo", _drive_action(drivers))
        return verdict("at-risk", f"{what}: the interval straddles the yield target "
                       f"{percent(target)}{side}.", "monte-carlo",
                       "Run more samples to decide, or tighten the bands that drive the "
                       "output.", _drive_action(drivers))
    if exact is not None:
        what = f"the exact yield of the {which} is {percent(exact.yield_)}"
        if exact.yield_ >= target:
            return verdict("pass", f"{what}, which meets the yield target {percent(target)}.",
                           "exact")
        return verdict("fail", f"{what}, below the yield target {percent(target)}.", "exact",
                       _drive_action(drivers))
    raise ValueError("a run estimates its yield by Monte Carlo or the exact method; this one did "
                     "neither")


def _failing_side(below: float, above: float, over_preload: float = 0.0) -> str:
    parts = []
    if below > 0:
        parts.append(f"{percent(below)} below the lower limit")
    if above > 0:
        parts.append(f"{percent(above)} above the upper limit")
    if over_preload > 0:
        parts.append(f"{percent(over_preload)} over the preload limit")
    return f" ({', '.join(parts)})" if parts else ""


def _drive_action(drivers: str) -> str:
    return f"Tighten or re-centre the rows that drive the output: {drivers}." if drivers else ""


def rollup(result: OutputsRunResult) -> list[dict]:
    """The roll-up of a run with several outputs: one row per output, worst first by the
    verdict of the bands the joint yield describes (the allocated ones where the joint
    allocation succeeded, else the workbook's): fail, at-risk, pass; then the lower yield;
    then the more frequent failure in the joint Monte Carlo. Each row: name, unit,
    lower_limit, upper_limit; status, yield (the one its verdict judged; None where none was
    computed), yield_method of the workbook bands as submitted; allocated_status,
    allocated_yield, allocated_yield_method of the allocated bands (None without a joint
    allocation that succeeded); joint_failure (the fraction of the joint Monte Carlo's
    samples outside this output's window); an rv-reducer output's row also its stage ('1',
    '2', '3' or 'total', its Outputs Stage)."""
    stages = {spec.name: spec.stage for spec in result.project.outputs if spec.stage is not None}
    rows = []
    for name, single in result.outputs:
        verdict = judge(single)
        allocated = judge_allocated(single)
        settings = single.project.settings
        rows.append({"name": name, "unit": settings.output_unit,
                     "lower_limit": settings.lower_limit, "upper_limit": settings.upper_limit,
                     "status": verdict.status, "yield": verdict.yield_,
                     "yield_method": verdict.yield_method,
                     "allocated_status": None if allocated is None else allocated.status,
                     "allocated_yield": None if allocated is None else allocated.yield_,
                     "allocated_yield_method": None if allocated is None
                     else allocated.yield_method,
                     "joint_failure": result.joint.failures[name]})
        if name in stages:
            rows[-1]["stage"] = stages[name].removeprefix("stage")

    def worst(row):
        status, value = ((row["allocated_status"], row["allocated_yield"])
                         if row["allocated_status"] is not None else (row["status"], row["yield"]))
        return -_RANK[status], 1.0 if value is None else value, -row["joint_failure"]

    rows.sort(key=worst)
    return rows


def judge_joint(result: OutputsRunResult) -> Verdict | None:
    """The verdict of the joint yield (every output inside its window at once) against the
    Settings' ``joint_yield_target``, None without one: rule 3 on the joint Monte Carlo, of
    the bands the outputs were run on (the allocated ones where the joint allocation
    succeeded)."""
    target = result.project.settings.joint_yield_target
    if target is None:
        return None
    joint = result.joint
    low, high = joint.interval
    bands = (ALLOCATED if result.allocation is not None and result.allocation.status == "optimal"
             else WORKBOOK)
    which = "allocated bands" if bands == ALLOCATED else "workbook bands as submitted"
    what = (f"the joint Monte Carlo yield of the {which} (every output inside its window at "
            "once) " + (f"is at least {percent(low)} (no failure in {joint.samples:,} samples)"
                        if joint.yield_ == 1.0 else
                        f"is {percent(joint.yield_)} (95 % CI {percent(low)} .. "
                        f"{percent(high)})"))
    figures = dict(yield_=joint.yield_, yield_ci95=(low, high), yield_method=joint.method)
    tighten = ((f"Tighten the rows that drive {joint.worst}, the output that fails most "
                "often in the joint run.",) if joint.worst is not None else ())
    if low >= target:
        return Verdict("pass", f"{what}, which meets the joint yield target {percent(target)}.",
                       "monte-carlo", bands, target, **figures)
    if high < target:
        return Verdict("fail", f"{what}, below the joint yield target {percent(target)}; "
                       f"{joint.worst} fails most often.", "monte-carlo", bands, target,
                       tighten, **figures)
    return Verdict("at-risk", f"{what}: the interval straddles the joint yield target "
                   f"{percent(target)}.", "monte-carlo", bands, target,
                   ("Run more samples to decide.", *tighten), **figures)
