"""The one stack evaluation shared by the linear and the RV models (docs/model.md, section 6).

output = base + sum_j a_j * x_j + root_scale * sqrt(sum_k (c_k * x_k)^2)

x_j is a contributor's actual deviation (its ``Nominal`` plus the deviation drawn from its
band)  [mm]; a_j its sensitivity  [output unit / mm]. A linear stack has no root term; the
RV model puts stage 1's root-sum-square Jn there (docs/model.md section 2), with
root_scale = -stage1_scale < 0. Stages split the output into named parts that add up to
the total.

The statistics follow the textbook methods (Drake, *Dimensioning and Tolerancing
Handbook*, McGraw-Hill 1999, ch. 9 "Traditional approaches to analyzing mechanical
tolerance stacks"): worst case, RSS at k sigma, modified RSS (Drake's correction factor
Cf = 0.5 (T_wc - T_rss) / (T_rss (sqrt(n) - 1)) + 1), and the statistical "six sigma"
method with per-row Cp, Cpk and mean shift.

The mean is the expected output E[output], exactly, root term included (docs/model.md 6.2):
with Q = sum_k (c_k x_k)^2 and R = sqrt(Q),

    sqrt(q) = 1 / (2 sqrt(pi)) * integral_0^inf (1 - exp(-t q)) t^(-3/2) dt
    E[R]    = 1 / (2 sqrt(pi)) * integral_0^inf (1 - prod_k E[exp(-t c_k^2 x_k^2)]) t^(-3/2) dt

because the rows are independent. Each factor is one row's Laplace transform of x^2, in
closed form (normal, uniform, triangular, truncated normal, Rayleigh; erf / erfc), or, where
t c_k^2 max x^2 <= 4 and 1 - E[exp(-s x^2)] would cancel, a 64-point Gauss-Legendre rule of
E[1 - exp(-s x^2)] over the band. The outer integral, after t = exp(2u) / E[Q], is a
trapezoidal sum in u over [-36, 36] with step 1/8: the integrand decays like exp(-|u|) and
is analytic in the strip |Im u| < pi/4, so the error is of order exp(-pi^2 / (2 h)) ~ 1e-17
(tested against closed forms: E|x| = a/2, chi and Rice means, and 2-D quadrature).
The value at the mean inputs, R(mu), is kept as ``at_mean_inputs``: by Jensen
R(mu) <= E[R] <= sqrt(E[Q]), and the old RMS-point value sqrt(E[Q]) is the upper end.

The output sigma is exact too: root and linear rows are disjoint and every row is
independent, so Var(output) = sum_linear (a_j sigma_j)^2 + root_scale^2 (E[Q] - E[R]^2) with
E[Q] = sum_k c_k^2 (mu_k^2 + sigma_k^2). RSS (mean -+ k sigma) and the six-sigma Cpk use this
mean and sigma. Each root row is reported with a *variance-equivalent* sensitivity: its
derivative at the RMS point x*_k = sqrt(mu_k^2 + sigma_k^2) scaled by one common factor so
that sum_root (a_k sigma_k)^2 = root_scale^2 Var(R); every consumer that sums
(a sigma)^2 (variance shares, the allocation's fixed variance, the workbook's live RSS
formula) then adds up to the exact sigma. Monte Carlo evaluates the root term per sample.

Correlated linear rows (``Stack.correlation``, R; tolalloc.correlation): Sigma = D R D with
D = diag(sigma_j), so Var(output) = a^T Sigma a (the root term's rows stay independent) and
each row's variance share is its covariance share s_j (R s)_j / s^T R s, s = a sigma
(:func:`covariance_contributions`). The mean does not change (each row keeps its marginal).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .distributions import moments, normal_cdf, sampling
from .units import LENGTH_UNITS


@dataclass(frozen=True)
class Contributor:
    """One error source: a deviation band, how it is distributed and how it acts.

    Lengths are stored in mm whatever the row's ``unit`` (the unit it was given in,
    kept for display and for the cost model, whose widths are in that unit).

    id : str                     as written by the user
    lower, upper : float  [mm]   the deviation band
    nominal : float  [mm]        the dimension's nominal value (0 for deviations)
    sensitivity : float | None   [output unit / mm]; None: the model supplies it
    model_id : str | None        canonical ID of a contributor the RV model knows
    stage : str                  "1", "2", "3" for the RV model; a free label otherwise
    shift_direction : float | None
        where a Cp/Cpk mean shift sits: +1 toward the band's Upper end, -1 toward Lower,
        None unknown (then :attr:`Stack.shift_side` decides; docs/model.md 6.5)
    """

    id: str
    lower: float
    upper: float
    nominal: float = 0.0
    sensitivity: float | None = None
    model_id: str | None = None
    stage: str = ""
    distribution: str = "uniform"
    cp: float | None = None
    cpk: float | None = None
    description: str = ""
    #: the band as the sheet writes it (its cells' text and where), for the report
    band_written: str = ""
    unit: str = "mm"
    supplier: str = ""
    notes: str = ""
    # allocation inputs; all lengths in mm, cost parameters for widths in the row's unit
    min_width: float | None = None
    envelope_lower: float | None = None
    envelope_upper: float | None = None
    locked: bool = False
    cost_model: str = "reciprocal-power"
    cost_a: float = 0.0
    cost_b: float = 1.0
    cost_k: float = 1.0
    cost_tau: float | None = None
    #: the spreadsheet row the contributor came from (for messages), if any
    row: int | None = None
    shift_direction: float | None = None
    #: the Correlation group (one lot / one setup): rows of one group are correlated with
    #: the Settings' group_correlation (tolalloc.correlation); '' none
    group: str = ""
    #: a normal scale mixture: each sample's sigma uniform on [sigma_floor s, s], the
    #: mixture's standard deviation the band's sigma (a diametral position at MMC / LMC:
    #: the zone of each part's size, tolalloc.gdt; drawn by
    #: distributions.contributor_sampling); None: one sigma
    sigma_floor: float | None = None

    @property
    def width(self) -> float:
        """upper - lower  [mm]."""
        return self.upper - self.lower

    @property
    def unit_scale(self) -> float:
        """mm per unit of the row (1 for mm, 1e-3 for um)."""
        return LENGTH_UNITS[self.unit]


@dataclass(frozen=True, eq=False)  # holds arrays: compare stacks by identity
class Stack:
    """A resolved stack: every sensitivity known, stages named, optional root term.

    contributors : tuple[Contributor, ...]
    sensitivities : ndarray (n,)  [output unit / mm]  linear part (0 for root rows)
    row_stages : tuple[str, ...]  stage key of each row ('total' for a stack without stages)
    stages : tuple[str, ...]      stage keys in order, e.g. ('stage1', 'stage2', 'stage3')
    base : dict[str, float]       the model's own output per stage with x = 0
    root_weights : ndarray (n,)   c_k for root rows, 0 elsewhere  [1]
    root_scale : float            output per mm of the root  [output unit / mm]
    root_stage : str              the stage the root term belongs to
    unit : str                    output unit
    shift_side : float            +1 or -1: the side a mean shift of unknown direction takes,
                                  relative to the output-raising side (:func:`row_directions`)
    """

    contributors: tuple[Contributor, ...]
    sensitivities: np.ndarray
    row_stages: tuple[str, ...]
    stages: tuple[str, ...]
    base: dict[str, float]
    unit: str
    root_weights: np.ndarray | None = None
    root_scale: float = 0.0
    root_stage: str = ""
    shift_side: float = 1.0
    #: the formula model's output, ``function(X)`` with X the rows' values (rows, block) [mm]
    #: in stack order; the Monte Carlo evaluates it instead of the linear rows
    #: (tolalloc.montecarlo); the sensitivities are then its gradient at the nominal
    function: object = field(default=None, repr=False, compare=False)
    #: the rows' correlation matrix R (n, n) in stack order, or None: independent rows
    #: (tolalloc.correlation); Var(output) = a^T D R D a, D = diag(sigma_j)
    correlation: np.ndarray | None = field(default=None, repr=False, compare=False)
    _stage_matrix: np.ndarray = field(init=False, repr=False, compare=False)
    _root_rows: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if self.shift_side not in (1.0, -1.0):
            raise ValueError(f"shift_side must be +1 or -1, got {self.shift_side!r}")
        matrix = np.zeros((len(self.contributors), len(self.stages)))
        for j, stage in enumerate(self.row_stages):
            matrix[j, self.stages.index(stage)] = self.sensitivities[j]
        object.__setattr__(self, "_stage_matrix", matrix)
        rows = (np.zeros(0, dtype=int) if self.root_weights is None
                else np.flatnonzero(self.root_weights))
        object.__setattr__(self, "_root_rows", rows)

    @property
    def has_stages(self) -> bool:
        return self.stages != ("total",)

    @property
    def root_rows(self) -> np.ndarray:
        """Indices of the rows inside the root term."""
        return self._root_rows

    @property
    def ids(self) -> list[str]:
        return [c.id for c in self.contributors]

    def nominal_vector(self) -> np.ndarray:
        """x at every deviation zero: the rows' nominal values  [mm]."""
        return np.array([c.nominal for c in self.contributors], dtype=float)

    def root(self, x: np.ndarray) -> np.ndarray:
        """sqrt(sum_k (c_k x_k)^2) over the root rows  [mm]; x (..., n)."""
        rows = self.root_rows
        if rows.size == 0:
            return np.zeros(np.shape(x)[:-1])
        weighted = x[..., rows] * self.root_weights[rows]
        return np.sqrt(np.einsum("...k,...k->...", weighted, weighted))

    def evaluate(self, x) -> dict[str, np.ndarray]:
        """The output of every stage and the total for actual deviations x  [mm].

        x : array_like (..., n), the last axis over contributors in stack order.
        Returns a dict stage -> array (...,) and 'total'  [output unit].
        """
        x = np.asarray(x, dtype=float)
        parts = x @ self._stage_matrix
        result = {}
        for s, stage in enumerate(self.stages):
            value = parts[..., s] + self.base.get(stage, 0.0)
            if stage == self.root_stage:
                value = value + self.root_scale * self.root(x)
            result[stage] = value
        if self.has_stages:
            result["total"] = sum(result[s] for s in self.stages)
        return result


def stage_rows(stack: Stack, stage: str) -> np.ndarray:
    """Indices of the rows of one stage of ``stack`` ('total': every row)."""
    if stage == "total":
        return np.arange(len(stack.contributors))
    if stage not in stack.stages:
        raise ValueError(f"no stage {stage!r} in a stack of stages {list(stack.stages)}")
    return np.array([j for j, s in enumerate(stack.row_stages) if s == stage], dtype=int)


def stage_stack(stack: Stack, stage: str) -> Stack:
    """One stage of a staged stack as a stack of its own (one output of an RV Outputs sheet,
    tolalloc.outputs): that stage's rows only (the other stages' rows do not enter it), its
    base as the constant and the root term where it is that stage's; its 'total' is the
    stage's value, ``stack.evaluate(x)[stage]``. 'total' is the stack itself."""
    if stage == "total":
        return stack
    if stack.function is not None:
        raise ValueError("a formula model's stack has no stages")
    rows = stage_rows(stack, stage)
    root = stack.root_stage == stage and stack.root_rows.size > 0
    correlation = (None if stack.correlation is None
                   else stack.correlation[np.ix_(rows, rows)])
    return Stack(tuple(stack.contributors[j] for j in rows),
                 np.asarray(stack.sensitivities, dtype=float)[rows], ("total",) * rows.size,
                 ("total",), {"total": float(stack.base.get(stage, 0.0))}, stack.unit,
                 root_weights=stack.root_weights[rows] if root else None,
                 root_scale=stack.root_scale if root else 0.0,
                 root_stage="total" if root else "", shift_side=stack.shift_side,
                 correlation=correlation)


@dataclass(frozen=True)
class RowStatistics:
    """What the stack statistics say about one contributor.

    sensitivity : effective sensitivity [output unit / mm] (the root term linearised)
    mean, sigma, shift : [mm]; cp, cpk : [1]
    variance_share : share of the output variance (linearised), sums to 1
    worst_case_share : share of the worst-case range |a| w / sum |a| w
    """

    id: str
    stage: str
    sensitivity: float
    lower: float
    upper: float
    mean: float
    sigma: float
    cp: float
    cpk: float
    shift: float
    variance_share: float
    worst_case_share: float


@dataclass(frozen=True)
class StackResult:
    """Deterministic stack results (no sampling). Output values in ``unit``.

    nominal : dict stage -> value at every deviation zero, with 'total'
    mean : dict stage -> the expected output E[stage], exact (root term included), with 'total'
    at_mean_inputs : dict stage -> the output with every row at its mean (the stack is
        linear except for the root term, so only the root stage differs from ``mean``)
    worst_case : dict stage -> (min, max), with 'total'
    rss : mean (= mean['total']), exact sigma and mean -+ k sigma;  mrss : Drake's modified RSS
    statistical : six-sigma assembly capability against the limits
    shift_side : the stack's side for mean shifts of unknown direction (+1 / -1)
    """

    unit: str
    lower_limit: float
    upper_limit: float
    nominal: dict[str, float]
    mean: dict[str, float]
    worst_case: dict[str, tuple[float, float]]
    rss_mean: float
    rss_sigma: float
    rss_k: float
    mrss_factor: float
    statistical: dict[str, float]
    rows: tuple[RowStatistics, ...]
    at_mean_inputs: dict[str, float] = field(default_factory=dict)
    shift_side: float = 1.0

    @property
    def rss_min(self) -> float:
        return self.rss_mean - self.rss_k * self.rss_sigma

    @property
    def rss_max(self) -> float:
        return self.rss_mean + self.rss_k * self.rss_sigma

    @property
    def mrss_min(self) -> float:
        return self.rss_mean - self.mrss_factor * self.rss_k * self.rss_sigma

    @property
    def mrss_max(self) -> float:
        return self.rss_mean + self.mrss_factor * self.rss_k * self.rss_sigma


def _scalar(values: dict[str, np.ndarray]) -> dict[str, float]:
    return {k: float(v) for k, v in values.items()}


def row_directions(stack: Stack) -> np.ndarray:
    """The side each row's Cp/Cpk mean shift goes to: +1 (toward Upper) or -1 per row.

    A row's own ``shift_direction`` wins. Otherwise the direction is ``stack.shift_side``
    times the side of the band that raises the output: linear rows follow their
    sensitivity's sign; inside the root term (root_scale < 0) a larger |x| lowers the
    output, so a root row points toward zero. Every consumer of the shift (statistics, Monte
    Carlo, the exact method, the workbook's live formulas) takes it from here
    (docs/model.md 6.5).
    """
    direction = np.sign(np.asarray(stack.sensitivities, dtype=float))
    rows = stack.root_rows
    if rows.size:
        centres = np.array([c.nominal + 0.5 * (c.lower + c.upper) for c in stack.contributors])
        direction[rows] = np.sign(stack.root_scale) * np.sign(centres[rows])
    direction[direction == 0] = 1.0
    direction *= stack.shift_side
    for j, c in enumerate(stack.contributors):
        if c.shift_direction is not None:
            direction[j] = 1.0 if c.shift_direction > 0 else -1.0
    return direction


def unknown_shift_rows(stack: Stack) -> list[str]:
    """IDs of the rows whose mean shift has no given direction: normal rows with Cp and a
    Cpk below it and no ``shift_direction`` (docs/model.md 6.6)."""
    return [c.id for c in stack.contributors
            if c.distribution == "normal" and c.cp is not None and c.cpk is not None
            and c.cpk < c.cp and c.shift_direction is None]


def row_moments(stack: Stack):
    """(mean, sigma) arrays of every row's deviation  [mm] and the Moments objects.

    The mean includes the row's nominal value.
    """
    direction = row_directions(stack)
    found = [moments(c.distribution, c.lower, c.upper, c.cp, c.cpk, d)
             for c, d in zip(stack.contributors, direction)]
    mean = np.array([c.nominal + m.mean for c, m in zip(stack.contributors, found)])
    sigma = np.array([m.sigma for m in found])
    return mean, sigma, found


def worst_case(stack: Stack) -> dict[str, tuple[float, float]]:
    """Exact worst-case (min, max) of every stage and the total  [output unit].

    Linear rows take the band end that lowers / raises the output; the root term is
    largest with every |x_k| at its largest and smallest with every |x_k| at its smallest
    (0 where the band spans zero). Root and linear rows are disjoint, so this is exact.
    """
    low = np.array([c.nominal + c.lower for c in stack.contributors])
    high = np.array([c.nominal + c.upper for c in stack.contributors])
    a = stack.sensitivities
    result: dict[str, tuple[float, float]] = {}
    for stage in stack.stages:
        rows = np.array([s == stage for s in stack.row_stages])
        lo = stack.base.get(stage, 0.0) + float(np.sum(np.minimum(a * low, a * high)[rows]))
        hi = stack.base.get(stage, 0.0) + float(np.sum(np.maximum(a * low, a * high)[rows]))
        if stage == stack.root_stage and stack.root_rows.size:
            big = np.maximum(np.abs(low), np.abs(high))
            small = np.where((low <= 0) & (high >= 0), 0.0, np.minimum(np.abs(low), np.abs(high)))
            r_big, r_small = float(stack.root(big)), float(stack.root(small))
            # root_scale < 0: the largest root gives the smallest output
            ends = (stack.root_scale * r_big, stack.root_scale * r_small)
            lo, hi = lo + min(ends), hi + max(ends)
        result[stage] = (lo, hi)
    if stack.has_stages:
        result["total"] = (sum(result[s][0] for s in stack.stages),
                           sum(result[s][1] for s in stack.stages))
    return result


def effective_sensitivities(stack: Stack, mean: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Sensitivities with the root rows linearised at the RMS point  [output unit / mm].

    d/dx_k [root_scale * R] = root_scale * c_k^2 x*_k / R*,  x*_k = sqrt(mu_k^2 + sigma_k^2).
    """
    a = stack.sensitivities.astype(float).copy()
    rows = stack.root_rows
    if rows.size:
        x_star = np.sqrt(mean ** 2 + sigma ** 2)
        r_star = float(stack.root(x_star))
        if r_star > 0:
            c = stack.root_weights[rows]
            a[rows] = stack.root_scale * c ** 2 * x_star[rows] / r_star
    return a


# --------------------------------------------------------------------------------------
# The root term's exact moments (docs/model.md 6.2)
# --------------------------------------------------------------------------------------

#: Gauss-Legendre rule on [-1, 1] for the small-s branch of the Laplace transforms.
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(64)
#: Rayleigh variates beyond this many scales carry less than 1e-18 of the mass.
_RAYLEIGH_CUT = math.sqrt(-2.0 * math.log(1e-18))
#: below this s * max x^2 the transform's complement is integrated directly (no cancellation).
_SMALL_EXPONENT = 4.0
#: outer trapezoidal rule in u (t = exp(2u) / E[Q]): range and step.
_U_RANGE, _U_STEP = 36.0, 0.125

def _erf_difference(p, q) -> np.ndarray:
    """erf(q) - erf(p) for p <= q, from erfc so that tails do not cancel."""
    from scipy.special import erfc  # here, not at import: `import tolalloc.stack` stays scipy-free

    p, q = np.broadcast_arrays(np.asarray(p, dtype=float), np.asarray(q, dtype=float))
    right = p >= 0   # both on the right: erfc(p) - erfc(q)
    left = q <= 0    # both on the left: erfc(-q) - erfc(-p)
    return np.where(right, erfc(np.where(right, p, 0.0)) - erfc(np.where(right, q, 0.0)),
                    np.where(left, erfc(-np.where(left, q, 0.0)) - erfc(-np.where(left, p, 0.0)),
                             2.0 - erfc(q) - erfc(-p)))


def _standard_rule(kind: str, bound: float) -> tuple[np.ndarray, np.ndarray]:
    """Nodes v_i and weights (density included, summing to 1) of a standard variate."""
    if kind == "uniform":
        return 0.5 * (_GL_NODES + 1.0), 0.5 * _GL_WEIGHTS
    if kind == "triangular":  # density 1 - |v| on [-1, 1], one rule per side of the peak
        half = 0.5 * (_GL_NODES + 1.0)
        nodes = np.concatenate((half - 1.0, half))
        weights = np.concatenate((0.5 * _GL_WEIGHTS * half, 0.5 * _GL_WEIGHTS * (1.0 - half)))
        return nodes, weights
    if kind == "truncated-normal":
        nodes = bound * _GL_NODES
        weights = bound * _GL_WEIGHTS * np.exp(-0.5 * nodes ** 2)
    elif kind == "rayleigh":
        nodes = 0.5 * _RAYLEIGH_CUT * (_GL_NODES + 1.0)
        weights = 0.5 * _RAYLEIGH_CUT * _GL_WEIGHTS * nodes * np.exp(-0.5 * nodes ** 2)
    else:
        raise ValueError(f"no quadrature rule for {kind!r}")
    return nodes, weights / weights.sum()


def _support(kind: str, bound: float) -> tuple[float, float]:
    return {"uniform": (0.0, 1.0), "triangular": (-1.0, 1.0),
            "truncated-normal": (-bound, bound), "rayleigh": (0.0, _RAYLEIGH_CUT)}[kind]


def _laplace_complement(kind: str, m: float, scale: float, bound: float, s) -> np.ndarray:
    """psi(s) = E[1 - exp(-s x^2)] of x = m + scale * v, v a standard variate  [1].

    Closed forms of E[exp(-s x^2)] (docs/model.md 6.2); where s max x^2 <= 4 the complement
    itself is integrated (Gauss-Legendre), which keeps its relative accuracy as s -> 0.
    """
    s = np.asarray(s, dtype=float)
    if scale == 0.0:
        return -np.expm1(-s * m * m)
    if kind == "normal":
        beta = 1.0 + 2.0 * s * scale * scale
        return -np.expm1(-0.5 * np.log1p(2.0 * s * scale * scale) - s * m * m / beta)
    low, high = _support(kind, bound)
    largest = max(abs(m + scale * low), abs(m + scale * high)) ** 2
    small = s * largest <= _SMALL_EXPONENT
    result = np.empty_like(s)
    if np.any(small):
        nodes, weights = _standard_rule(kind, bound)
        x2 = (m + scale * nodes) ** 2
        result[small] = -np.expm1(-s[small, None] * x2) @ weights
    big = ~small
    if np.any(big):
        result[big] = 1.0 - _laplace(kind, m, scale, bound, s[big])
    return result


def _laplace(kind: str, m: float, scale: float, bound: float, s: np.ndarray) -> np.ndarray:
    """E[exp(-s x^2)], x = m + scale * v, in closed form (s > 0)."""
    root = np.sqrt(s)
    spread = math.sqrt(math.pi) / (2.0 * root)

    def i0(a, b):  # integral_a^b exp(-s x^2) dx
        return spread * _erf_difference(root * a, root * b)

    def i1(a, b):  # integral_a^b x exp(-s x^2) dx
        return (np.exp(-s * a * a) - np.exp(-s * b * b)) / (2.0 * s)

    if kind == "uniform":
        a, b = m, m + scale
        return i0(a, b) / scale
    if kind == "triangular":  # density (x - a)/w^2 on [a, p], (b - x)/w^2 on [p, b]
        a, p, b = m - scale, m, m + scale
        left = i1(a, p) - a * i0(a, p)
        right = b * i0(p, b) - i1(p, b)
        return (left + right) / (scale * scale)
    beta = 1.0 + 2.0 * s * scale * scale
    if kind == "truncated-normal":  # complete the square in v: centre -2 s scale m / beta
        centre = -2.0 * s * scale * m / beta
        width = np.sqrt(beta / 2.0)
        mass = _erf_difference(-bound / math.sqrt(2.0), bound / math.sqrt(2.0))
        inside = _erf_difference(width * (-bound - centre), width * (bound - centre))
        return np.exp(-s * m * m / beta) / np.sqrt(beta) * inside / mass
    if kind == "rayleigh":  # density v exp(-v^2/2), v >= 0; centre r_c = 2 s scale m / beta
        from scipy.special import erfc

        centre = 2.0 * s * scale * m / beta
        tail = erfc(np.sqrt(beta / 2.0) * centre)
        return (np.exp(-s * m * m) / beta
                - centre * np.sqrt(math.pi / (2.0 * beta)) * np.exp(-s * m * m / beta) * tail)
    raise ValueError(f"unknown kind {kind!r}")


@dataclass(frozen=True)
class RootMoments:
    """Exact moments of the root term R = sqrt(Q), Q = sum_k (c_k x_k)^2 (docs/model.md 6.2).

    expected : E[R]  [mm];  mean_square : E[Q]  [mm^2];  at_mean_inputs : R(mu)  [mm]
    """

    expected: float
    mean_square: float
    at_mean_inputs: float

    @property
    def variance(self) -> float:
        """Var(R) = E[Q] - E[R]^2  [mm^2] (never below 0 from rounding)."""
        return max(0.0, self.mean_square - self.expected ** 2)


def root_moments(stack: Stack) -> RootMoments:
    """E[R], E[Q] and R(mu) of the stack's root term (zeros without one)  [mm, mm^2, mm]."""
    rows = stack.root_rows
    if rows.size == 0:
        return RootMoments(0.0, 0.0, 0.0)
    mean_x, sigma_x, _ = row_moments(stack)
    c = stack.root_weights[rows]
    mean_square = float(np.sum(c ** 2 * (mean_x[rows] ** 2 + sigma_x[rows] ** 2)))
    at_mean = float(stack.root(mean_x))
    if mean_square == 0.0:
        return RootMoments(0.0, 0.0, at_mean)
    direction = row_directions(stack)
    u = np.arange(-_U_RANGE, _U_RANGE + 0.5 * _U_STEP, _U_STEP)
    t = np.exp(2.0 * u) / mean_square
    log_product = np.zeros_like(u)
    for k in rows:
        contributor = stack.contributors[k]
        plan = sampling(contributor.distribution, contributor.lower, contributor.upper,
                        contributor.cp, contributor.cpk, direction[k])
        psi = _laplace_complement(plan.kind, contributor.nominal + plan.offset, plan.scale,
                                  plan.bound, t * stack.root_weights[k] ** 2)
        with np.errstate(divide="ignore"):
            log_product += np.log1p(-np.minimum(psi, 1.0))
    integrand = -np.expm1(log_product) * np.exp(-u)
    # sqrt(q) = 1/(2 sqrt pi) int (1 - e^{-tq}) t^{-3/2} dt, and with t = e^{2u}/E[Q]
    # dt t^{-3/2} = 2 sqrt(E[Q]) e^{-u} du
    expected = math.sqrt(mean_square / math.pi) * _U_STEP * float(integrand.sum())
    return RootMoments(expected, mean_square, at_mean)


def root_term_mean(stack: Stack) -> float:
    """root_scale * E[R]: the root term's expected contribution to the output  [output unit]."""
    return stack.root_scale * root_moments(stack).expected


def statistical_sensitivities(stack: Stack, mean: np.ndarray, sigma: np.ndarray,
                              moments_of_root: RootMoments) -> np.ndarray:
    """Sensitivities whose (a sigma)^2 add up to the exact output variance  [output unit / mm].

    Linear rows: their own a_j. Root rows: the derivative at the RMS point
    (:func:`effective_sensitivities`) times one factor that makes
    sum_root (a_k sigma_k)^2 = root_scale^2 Var(R) (module docstring).
    """
    a = effective_sensitivities(stack, mean, sigma)
    rows = stack.root_rows
    if rows.size:
        linearised = float(np.sum((a[rows] * sigma[rows]) ** 2))
        exact = stack.root_scale ** 2 * moments_of_root.variance
        a[rows] *= math.sqrt(exact / linearised) if linearised > 0 else 0.0
    return a


def covariance_contributions(stack: Stack, spread: np.ndarray) -> np.ndarray:
    """Each row's part of Var(output) = s^T R s, s_j = a_j sigma_j  [output unit^2]: s_j (R s)_j
    (the covariance share; s_j^2 for independent rows, R = I). They add up to the variance;
    a row correlated negatively with the rest can have a negative part. The root term's rows
    are never correlated (tolalloc.project.build_stack refuses it), so its exact variance
    stands."""
    spread = np.asarray(spread, dtype=float)
    if stack.correlation is None:
        return spread ** 2
    return spread * (stack.correlation @ spread)


def modified_rss_factor(worst_half_width: float, rss_half_width: float, n: int) -> float:
    """Drake's correction factor Cf for modified RSS (Handbook ch. 9).

    Cf = 0.5 (T_wc - T_rss) / (T_rss (sqrt(n) - 1)) + 1; 1 for n <= 1 or no spread.
    Equal tolerances give Cf = 1.5 (Bender's factor). Cf never drops below 1: with few
    uniform rows the RSS band can exceed the worst case, and the correction is meant to
    widen RSS toward the worst case, never to narrow it.
    """
    if n <= 1 or rss_half_width <= 0:
        return 1.0
    factor = 0.5 * (worst_half_width - rss_half_width) / (rss_half_width * (math.sqrt(n) - 1.0))
    return max(1.0, factor + 1.0)


def analyse(stack: Stack, lower_limit: float, upper_limit: float, k: float = 3.0) -> StackResult:
    """Nominal, mean, worst case, RSS, modified RSS and six-sigma statistics of a stack.

    lower_limit, upper_limit : float  [output unit]  the acceptance window
    k : float  the RSS coverage in sigmas (3: +-3 sigma)

    The mean and sigma are the exact moments of the output (module docstring); the RSS
    band is mean -+ k sigma and the six-sigma Cp / Cpk use the same two numbers.
    """
    nominal = _scalar(stack.evaluate(stack.nominal_vector()))
    mean_x, sigma_x, found = row_moments(stack)
    at_mean = _scalar(stack.evaluate(mean_x))
    root = root_moments(stack)
    mean = dict(at_mean)
    if stack.root_rows.size:
        correction = stack.root_scale * (root.expected - root.at_mean_inputs)
        mean[stack.root_stage] += correction
        if "total" in mean and stack.root_stage != "total":
            mean["total"] += correction
    wc = worst_case(stack)
    a_eff = statistical_sensitivities(stack, mean_x, sigma_x, root)
    contributions = covariance_contributions(stack, a_eff * sigma_x)
    variance = float(contributions.sum())
    sigma = math.sqrt(variance)
    rss_mean = mean["total"]
    wc_min, wc_max = wc["total"]
    spans = _worst_case_spans(stack, mean_x, sigma_x)
    active = int(np.count_nonzero(spans))
    cf = modified_rss_factor(0.5 * (wc_max - wc_min), k * sigma, active)
    window = upper_limit - lower_limit
    if sigma > 0:
        z_upper = (upper_limit - rss_mean) / sigma
        z_lower = (rss_mean - lower_limit) / sigma
        predicted = normal_cdf(z_upper) - normal_cdf(-z_lower)
        statistical = dict(mean=rss_mean, sigma=sigma, cp=window / (6.0 * sigma),
                           cpk=min(z_upper, z_lower) / 3.0, z_upper=z_upper, z_lower=z_lower,
                           predicted_yield=predicted, dpmo=(1.0 - predicted) * 1e6)
    else:
        inside = lower_limit <= rss_mean <= upper_limit
        statistical = dict(mean=rss_mean, sigma=0.0, cp=math.inf,
                           cpk=math.inf if inside else -math.inf, z_upper=math.inf,
                           z_lower=math.inf, predicted_yield=1.0 if inside else 0.0,
                           dpmo=0.0 if inside else 1e6)
    rows = tuple(
        RowStatistics(c.id, s, float(a), c.lower, c.upper, float(mx), float(sx), m.cp, m.cpk,
                      m.shift, float(v / variance) if variance > 0 else 0.0,
                      float(w / spans.sum()) if spans.sum() > 0 else 0.0)
        for c, s, a, mx, sx, m, v, w in zip(stack.contributors, stack.row_stages, a_eff, mean_x,
                                           sigma_x, found, contributions, spans))
    return StackResult(stack.unit, lower_limit, upper_limit, nominal, mean, wc, rss_mean, sigma,
                       k, cf, statistical, rows, at_mean, stack.shift_side)


def _worst_case_spans(stack: Stack, mean: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Each row's part of the worst-case range  [output unit]; they add up to its width.

    Linear rows: |a_j| w_j. The root term's exact range |root_scale| (R_max - R_min)
    (:func:`worst_case`) is split over its rows in proportion to |d/dx_k| w_k at the RMS point.
    """
    spans = np.array([abs(a) * c.width for a, c in zip(stack.sensitivities, stack.contributors)])
    rows = stack.root_rows
    if rows.size:
        low = np.array([c.nominal + c.lower for c in stack.contributors])
        high = np.array([c.nominal + c.upper for c in stack.contributors])
        big = np.maximum(np.abs(low), np.abs(high))
        small = np.where((low <= 0) & (high >= 0), 0.0, np.minimum(np.abs(low), np.abs(high)))
        width = abs(stack.root_scale) * (float(stack.root(big)) - float(stack.root(small)))
        local = np.abs(effective_sensitivities(stack, mean, sigma)[rows]) * (high - low)[rows]
        spans[rows] = width * local / local.sum() if local.sum() > 0 else 0.0
    return spans
