"""The problem data: the free rows as arrays and the fixed rows' constants (built once by
:func:`prepare`), the checks of the settings and cost parameters, and the problem's sizes."""
from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from ..distributions import moments
from ..errors import InputError, did_you_mean
from ..stack import Contributor, Stack, analyse, row_directions, worst_case
from ..units import LENGTH_UNITS
from .result import COST_MODELS, CRITERIA, METHODS

#: (at_limit, reason) of a row inside the RV model's stage-1 root term: kept at its band, its
#: exact contribution in the fixed constants (:func:`fixed_constants`)
ROOT_TERM_FIXED = ("root-term", "inside the stage-1 root term (not a linear contribution)")


def coverage_factor(yield_target: float, two_sided: bool) -> float:
    """z for a yield p: Phi^-1((1 + p) / 2) two-sided, Phi^-1(p) one-sided  [1].

    Phi^-1 from ``statistics.NormalDist`` (Wichura's AS241 algorithm).
    """
    p = (1.0 + yield_target) / 2.0 if two_sided else yield_target
    return NormalDist().inv_cdf(p)


def row_cost(contributor: Contributor, width: float) -> float:
    """C(w) of one row for a width  [mm], in the row's cost unit (math.inf at w = 0 for
    a power cost). The cost parameters apply to the width in the row's unit."""
    w = width / contributor.unit_scale
    if contributor.cost_model == "exponential":
        return contributor.cost_a + contributor.cost_b * math.exp(-w / contributor.cost_tau)
    if w <= 0:
        return math.inf if contributor.cost_b > 0 else contributor.cost_a
    return contributor.cost_a + contributor.cost_b / w ** contributor.cost_k


@dataclass(frozen=True)
class CostTable:
    """The cost parameters of a list of rows as arrays (cost_tau 1 where unused)."""

    unit_scale: np.ndarray   # mm per row unit
    a: np.ndarray
    b: np.ndarray
    k: np.ndarray
    tau: np.ndarray          # [row unit]
    exponential: np.ndarray  # bool

    @classmethod
    def of(cls, contributors) -> CostTable:
        table = np.array([(LENGTH_UNITS[c.unit], c.cost_a, c.cost_b, c.cost_k,
                           c.cost_tau if c.cost_model == "exponential" else 1.0,
                           c.cost_model == "exponential") for c in contributors],
                         dtype=float).reshape(-1, 6)
        return cls(*table[:, :5].T.copy(), table[:, 5] > 0)

    def costs(self, widths: np.ndarray) -> np.ndarray:
        """:func:`row_cost` of every row at these widths  [mm], vectorised."""
        w = np.asarray(widths, dtype=float) / self.unit_scale
        a, b = self.a, self.b
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            power = np.where(w > 0, a + b / w ** self.k, np.where(b > 0, np.inf, a))
            return np.where(self.exponential, a + b * np.exp(-w / self.tau), power)


@dataclass
class Problem:
    """Free rows as arrays (lengths in mm) and the fixed rows' constant contributions.

    With S = sum_j a_j c_j over the free rows (c_j = band centre  [mm]):
    worst-case  min = fixed_min + sum a n + S - sum |a| w / 2,  max = ... + S + sum |a| w / 2
    statistical mean = fixed_mean + sum a n + S + sum a (h - 1/2) w,
                sigma = sqrt(fixed_var + sum (a f w)^2)
    h_j: the row's mean above its lower end per unit width; f_j: sigma per unit width.
    """

    stack: Stack
    lower_limit: float
    upper_limit: float
    criterion: str
    z: float
    yield_target: float
    free: np.ndarray
    fixed: dict            # row index -> (at_limit, reason)
    a: np.ndarray
    nominal: np.ndarray
    lower0: np.ndarray
    upper0: np.ndarray
    envelope_lower: np.ndarray
    envelope_upper: np.ndarray
    min_width: np.ndarray
    scale: np.ndarray
    sigma_factor: np.ndarray
    mean_factor: np.ndarray
    fixed_min: float
    fixed_max: float
    fixed_mean: float
    fixed_var: float
    fixed_span_rows: dict  # row index -> its share of the fixed worst-case span  [output unit]
    fixed_var_rows: dict   # row index -> its variance  [output unit^2]
    costs: CostTable      # every row's cost parameters

    @property
    def window(self) -> float:
        return self.upper_limit - self.lower_limit

    @property
    def unit(self) -> str:
        return self.stack.unit

    def centre_interval(self, widths: np.ndarray) -> tuple[float, float]:
        """The S = sum a c the criterion allows for these free widths  [output unit]."""
        a, an = self.a, float(self.a @ self.nominal)
        if self.criterion == "worst-case":
            half = 0.5 * float(np.abs(a) @ widths)
            return (self.lower_limit - (self.fixed_min + an - half),
                    self.upper_limit - (self.fixed_max + an + half))
        offset = self.fixed_mean + an + float(a @ ((self.mean_factor - 0.5) * widths))
        spread = self.z * self.sigma(widths)
        return self.lower_limit + spread - offset, self.upper_limit - spread - offset

    def sigma(self, widths: np.ndarray) -> float:
        """sigma of the output for these free widths  [output unit]."""
        return math.sqrt(self.fixed_var + float(np.sum((self.a * self.sigma_factor * widths) ** 2)))

    def centre_boxes(self, widths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Range of a_j c_j with each band of these widths inside its envelope."""
        low = self.a * (self.envelope_lower + 0.5 * widths)
        high = self.a * (self.envelope_upper - 0.5 * widths)
        return np.minimum(low, high), np.maximum(low, high)

    def output_range(self, widths: np.ndarray, s: float) -> tuple[float, float]:
        """The criterion's output interval for these widths and S  [output unit]:
        worst-case [min, max] or [mean - z sigma, mean + z sigma]."""
        a, an = self.a, float(self.a @ self.nominal)
        if self.criterion == "worst-case":
            half = 0.5 * float(np.abs(a) @ widths)
            return self.fixed_min + an + s - half, self.fixed_max + an + s + half
        mean = self.fixed_mean + an + s + float(a @ ((self.mean_factor - 0.5) * widths))
        spread = self.z * self.sigma(widths)
        return mean - spread, mean + spread


def validate(stack: Stack, lower_limit, upper_limit, method, criterion, yield_target):
    problems = []
    if method not in METHODS:
        problems.append(f"Settings method: unknown allocation method {method!r}"
                        f"{did_you_mean(str(method), METHODS)}; use one of {', '.join(METHODS)}.")
    if criterion not in CRITERIA:
        problems.append(f"Settings criterion: unknown criterion {criterion!r}"
                        f"{did_you_mean(str(criterion), CRITERIA)}; use one of {', '.join(CRITERIA)}.")
    if math.isnan(lower_limit) or math.isnan(upper_limit) or lower_limit > upper_limit:
        problems.append(f"the output window [{lower_limit:g}, {upper_limit:g}] {stack.unit} is not an "
                        "interval; give lower_limit <= upper_limit.")
    if criterion == "statistical" and not 0.0 < yield_target < 1.0:
        problems.append(f"Settings yield_target: {yield_target:g} is not a fraction between 0 and 1 "
                        "(exclusive); give e.g. 0.9973 or 99.73%.")
    elif (criterion == "statistical" and yield_target <= 0.5
          and not (math.isfinite(lower_limit) and math.isfinite(upper_limit))):
        problems.append(f"Settings yield_target: {yield_target:g} with a one-sided window would put "
                        "the mean outside the limit (z <= 0); give a yield target above 0.5.")
    if criterion == "statistical" and stack.correlation is not None:
        problems.append("Settings criterion: the statistical allocation sums independent rows' "
                        "variances, and this stack correlates rows (the Correlation sheet or a "
                        "Correlation group), so its bands would not meet the yield target; use "
                        "criterion worst-case (correlation does not change the worst case) or "
                        "allocate without the correlations and check the yield with them.")
    def where(c):  # formatted on a problem only: this loop runs over every row
        return f"Contributors row {c.row} ({c.id})" if c.row is not None else f"contributor {c.id}"

    for c in stack.contributors:
        if c.cost_model not in COST_MODELS:
            problems.append(f"{where(c)}: unknown cost model {c.cost_model!r}"
                            f"{did_you_mean(c.cost_model, COST_MODELS)}; use one of "
                            f"{', '.join(COST_MODELS)}.")
        elif c.cost_model == "exponential" and not (c.cost_tau is not None and c.cost_tau > 0):
            problems.append(f"{where(c)}: the exponential cost model needs Cost tau > 0 (the width "
                            f"scale in {c.unit}), got {c.cost_tau}.")
        elif c.cost_model == "reciprocal-power" and not c.cost_k > 0:
            problems.append(f"{where(c)}: Cost k must be > 0 (1 reciprocal, 2 Spotts), got {c.cost_k:g}.")
        if c.cost_b < 0:
            problems.append(f"{where(c)}: Cost B must be >= 0 (cost falls as the band widens), "
                            f"got {c.cost_b:g}.")
        if c.min_width is not None and c.min_width < 0:
            problems.append(f"{where(c)}: Min width must be >= 0, got {c.min_width:g} mm.")
        low = c.lower if c.envelope_lower is None else c.envelope_lower
        high = c.upper if c.envelope_upper is None else c.envelope_upper
        if low > high:
            problems.append(f"{where(c)}: the envelope [{low:g}, {high:g}] mm is empty; give "
                            "Envelope lower <= Envelope upper.")
    if problems:
        raise InputError(problems)


def prepare(stack: Stack, lower_limit: float, upper_limit: float, criterion: str,
             yield_target: float) -> Problem:
    a_all = np.asarray(stack.sensitivities, dtype=float)
    root = set(stack.root_rows.tolist())
    # one pass over the rows: band, envelope (the band where blank), min width, nominal
    table = np.array([(c.lower, c.upper,
                       c.lower if c.envelope_lower is None else c.envelope_lower,
                       c.upper if c.envelope_upper is None else c.envelope_upper,
                       c.min_width or 0.0, c.nominal, c.locked) for c in stack.contributors],
                     dtype=float).reshape(-1, 7)
    fixed: dict[int, tuple[str, str]] = {}
    flagged = np.flatnonzero((table[:, 3] <= table[:, 2]) | (a_all == 0) | (table[:, 6] > 0))
    for j in sorted(root.union(flagged.tolist())):
        if j in root:
            fixed[j] = ROOT_TERM_FIXED
        elif table[j, 6]:
            fixed[j] = ("locked", "locked by the user")
        elif a_all[j] == 0:
            fixed[j] = ("zero-sensitivity", "zero sensitivity: the band does not change the output")
        else:
            fixed[j] = ("fixed-envelope", "its envelope has zero width")
    keep = np.ones(len(stack.contributors), dtype=bool)
    keep[list(fixed)] = False
    free = np.flatnonzero(keep)
    rows = [stack.contributors[j] for j in free.tolist()]

    def column(values):
        return np.array(values, dtype=float).reshape(len(rows))

    a = a_all[free]
    lower0, upper0, envelope_lower, envelope_upper, min_width, nominal = table[free, :6].T.copy()
    width0 = upper0 - lower0
    scale = np.where(width0 > 0, width0, envelope_upper - envelope_lower)
    # the side each row's Cp/Cpk mean shift takes: stack.row_directions is the one rule.
    # The moments scale with the band, so one unit band per distinct row kind suffices.
    kinds: dict[tuple, object] = {}
    unit_moments = []
    for c, d in zip(rows, row_directions(stack)[free]):
        key = (c.distribution, c.cp, c.cpk, float(d))
        if key not in kinds:
            kinds[key] = moments(c.distribution, 0.0, 1.0, c.cp, c.cpk, float(d))
        unit_moments.append(kinds[key])
    sigma_factor = column([m.sigma for m in unit_moments])
    mean_factor = column([m.mean for m in unit_moments])

    fixed_min, fixed_max, fixed_mean, fixed_var_rows, fixed_span_rows = fixed_constants(
        stack, sorted(fixed), lower_limit, upper_limit)
    two_sided = math.isfinite(lower_limit) and math.isfinite(upper_limit)
    z = coverage_factor(yield_target, two_sided) if criterion == "statistical" else 0.0
    return Problem(stack, float(lower_limit), float(upper_limit), criterion, z, yield_target,
                    free, fixed, a, nominal, lower0, upper0,
                    envelope_lower, envelope_upper, min_width, scale, sigma_factor, mean_factor,
                    fixed_min, fixed_max, fixed_mean, float(sum(fixed_var_rows.values())),
                    fixed_span_rows, fixed_var_rows, CostTable.of(stack.contributors))


def fixed_constants(stack: Stack, order: list[int], lower_limit: float = -math.inf,
                    upper_limit: float = math.inf) -> tuple[float, float, float, dict, dict]:
    """The constants of the rows ``order`` held at their bands, by tolalloc.stack on the
    stack of those rows alone (exact: the root term holds root rows only, so it separates
    from the other rows): (worst-case min, max, mean  [output unit], each row's variance
    [output unit^2] (the root rows' variance-equivalent), each row's share of the worst-case
    span  [output unit]), the stack's base included; every stage's base alone without rows."""
    if not order:
        base = float(sum(stack.base.get(s, 0.0) for s in stack.stages))
        return base, base, base, {}, {}
    kept = _sub_stack(stack, order)
    fixed_min, fixed_max = worst_case(kept)["total"]
    statistics = analyse(kept, lower_limit, upper_limit)
    var_rows = {j: (r.sensitivity * r.sigma) ** 2 for j, r in zip(order, statistics.rows)}
    span_rows = {j: abs(r.sensitivity) * stack.contributors[j].width
                 for j, r in zip(order, statistics.rows)}
    return fixed_min, fixed_max, statistics.rss_mean, var_rows, span_rows


def _sub_stack(stack: Stack, order: list[int]) -> Stack:
    """The stack of the rows ``order`` alone (same base, stages and root term)."""
    index = np.array(order, dtype=int)
    return Stack(tuple(stack.contributors[j] for j in order), stack.sensitivities[index],
                 tuple(stack.row_stages[j] for j in order), stack.stages, stack.base, stack.unit,
                 None if stack.root_weights is None else stack.root_weights[index],
                 stack.root_scale, stack.root_stage)


def fixed_centre_room(problem: Problem) -> np.ndarray:
    """The widest band about each current centre inside its envelope  [mm]."""
    centre = 0.5 * (problem.lower0 + problem.upper0)
    return np.maximum(2.0 * np.minimum(centre - problem.envelope_lower,
                                       problem.envelope_upper - centre), 0.0)


def window_size(lower: float, upper: float) -> float:
    """The window width, or the larger finite limit for a one-sided window  [output unit]."""
    if math.isfinite(upper - lower):
        return max(upper - lower, 1e-300)
    return max([abs(v) for v in (lower, upper) if math.isfinite(v)] + [1e-300])


def output_size(problem: Problem) -> float:
    """:func:`window_size` of the problem's window  [output unit]."""
    return window_size(problem.lower_limit, problem.upper_limit)
