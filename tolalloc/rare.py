"""Rare-event yields: FORM, SORM, importance sampling and subset simulation per side, with
honest intervals.

A plain Monte Carlo of N samples that sees k failures says little when k is small: at a
failure rate of 1e-6 it needs about 10^8 samples for a 20 % interval. Here every side of the
window is a limit state in standard normal space and is estimated where the failures are.

The standard space
------------------
Every contributor is independent; its value is x_j = T_j(u_j) = F_j^-1(Phi(u_j)), u_j
standard normal, with F_j the row's law exactly as the Monte Carlo reads it
(:func:`tolalloc.distributions.contributor_sampling`, the Cp / Cpk shift side from
:func:`tolalloc.stack.row_directions`, the row's nominal added): x = offset + scale v with

* uniform: v = Phi(u) in [0, 1];
* triangular on [-1, 1]: v = -1 + sqrt(2 Phi(u)) below the median, 1 - sqrt(2 Phi(-u)) above;
* rayleigh: v = sqrt(-2 ln Phi(-u)) (ln Phi from scipy.special.log_ndtr, exact in the tail);
* truncated-normal cut at +-a: v = Phi^-1(Phi(-a) + Phi(u) (1 - 2 Phi(-a))) below the median
  and its mirror above (each side computed from its own small tail);
* normal: v = u;
* a measured row (a quantile table): x = h(u), the table itself (it is tabulated in normal
  scores, :class:`tolalloc.distributions.QuantileTable`).

The Monte Carlo's sampler cuts unbounded tails at probability 2^-33 (a share of 1.2e-4 of
1 ppm per row); this transform does not.

The model is the one the Monte Carlo evaluates: a formula stack's ``function(X)`` (X the
rows' values (rows, m) in stack order [mm]), else :meth:`tolalloc.stack.Stack.evaluate`'s
'total' (linear rows and stage 1's exact root term). Staggered assembly is not modelled here.
The limit state of the upper side is g(u) = upper - T(u), of the lower side g(u) = T(u) -
lower; a unit fails where g < 0.

FORM
----
The design point (most probable failure point) u* minimises |u|^2 subject to g(u) <= 0;
beta = |u*| and P_FORM = Phi(-beta) (Hasofer & Lind 1974). The RV model's root term and a
formula's max / min make g piecewise smooth, so the search is SLSQP (scipy.optimize) on g
scaled by its gradient at the origin, with central-difference gradients (their average
across a kink), from several starts: the linearised design point and ``starts`` random
directions at the linearised beta. Converged points within beta_min + :data:`MIXTURE_SPREAD`
that differ in direction (angle above :data:`DISTINCT_COSINE`) are kept as separate design
points: several contacts that can bind, or both ends of a clearance.

SORM
----
At each design point the Hessian of g is taken by central differences, rotated so that the
last axis is the unit normal n = -grad g / |grad g| (into the failure region), and the
curvatures kappa_i are the eigenvalues of its tangential block divided by |grad g| (positive:
the surface bends away from the origin, less failure than FORM). Breitung (1984):
P = Phi(-beta) prod (1 + beta kappa_i)^-1/2; Hohenbichler & Rackwitz (1988): the same with
beta replaced by phi(beta) / Phi(-beta) (better at moderate beta); Tvedt's three-term
formula (Tvedt 1984; Madsen, Krenk & Lind, *Methods of Structural Safety*, 1986, 6.3):
P = A1 + A2 + A3, A1 Breitung's, A2 = (beta Phi(-beta) - phi(beta)) (prod (1 + beta
kappa_i)^-1/2 - prod (1 + (beta + 1) kappa_i)^-1/2), A3 = (beta + 1) (beta Phi(-beta) -
phi(beta)) (prod (1 + beta kappa_i)^-1/2 - Re prod (1 + (beta + i) kappa_i)^-1/2), i the
imaginary unit (the principal square root). Undefined (None) when a real factor is not
positive, and not computed above :data:`SORM_MAX_ROWS` rows (the Hessian
takes 4 n^2 model evaluations).

Importance sampling
-------------------
Samples u ~ q = sum_k w_k N(u*_k, I), a mixture over the side's design points with weights
w_k proportional to Phi(-beta_k); each carries the weight phi(u) / q(u) =
1 / sum_k w_k exp(u . u*_k - |u*_k|^2 / 2) (logsumexp). The estimate is the mean of
1{g < 0} phi / q over N samples; its 95 % interval is the CLT interval of that weighted mean,
p +- z s / sqrt(N) with s the sample standard deviation of the weighted indicators (the
estimator's own variance, not a binomial one), and the effective sample size of the failing
samples, (sum w)^2 / sum w^2, is reported beside it. Batches of :data:`IS_BATCH` are drawn
until the relative half-width is under the target with at least :data:`MIN_FAILURES` failing
samples, or ``max_samples`` are spent (then the result says the target was not reached).

Subset simulation
-----------------
Au & Beck (2001), "Estimation of small failure probabilities in high dimensions by subset
simulation", Probabilistic Engineering Mechanics 16(4): P(g < 0) as a product of
conditional probabilities of nested regions g < b_1 < ... : a level of
:data:`SUBSET_SAMPLES` N samples, the threshold b_k its p0 = :data:`SUBSET_P0` quantile of g,
the p0 N samples below it the seeds of Markov chains (the modified Metropolis algorithm:
each coordinate proposed from N(u_j, 1) and kept with probability min(1, phi(xi_j) /
phi(u_j)), the candidate taken where it stays below b_k) of 1 / p0 states each, the next
level's N samples; once b_k <= 0, P = p0^(k-1) (failures of the last level) / N. It needs no
design point and follows a failure region of any shape or number of pieces.

Its interval: the chains make one run's levels correlated, so rather than Au & Beck's
approximate coefficient of variation the estimate is the mean of R independent runs and
its 95 % interval the Student t interval of that mean (R - 1 degrees of freedom; at least
:data:`SUBSET_RUNS` runs, more until the relative half-width is under the target or
``max_samples`` are spent). A run's bias is O(1 / N) (Au & Beck), far inside that interval.

The choice (:func:`rare_yield`)
-------------------------------
* a linear stack (no root term, no function): the exact convolution (tolalloc.exact), both
  sides; the interval is its grid error estimate (the change from step h to h / 2) plus the
  FFT's round-off, the lattice's points times 2^-52, either side;
* otherwise per side: a plain Monte Carlo of ``pilot`` samples in the same standard space,
  extended (both sides' samples together) to the size its observed rate needs for the
  target, 1.5 (z / target)^2 (1 - p) / p, where a side has failures and that size is within
  ``max_samples``; when the Clopper-Pearson interval's relative half-width is then under the
  target, that is the side's result; otherwise importance sampling. (A mixture over a few
  design points covers a failure region poorly where it is not near them, e.g. the
  pin-in-bore's ring of offsets |e| > clearance in every direction; the plain Monte Carlo
  is honest wherever its failures can be counted.) Importance sampling only where the side
  has one design point; subset simulation where it has none, or several (a failure region
  in pieces, or curved round the origin like that ring, which a mixture covers poorly), or
  where the importance sampling does not reach the target within ``max_samples``; where a
  subset simulation reaches no failure, the importance sampling of the mixture, else the
  plain Monte Carlo, said to be wider than asked. FORM and SORM are beside as a check (and
  give the design point).

The yield's interval is formed from the two sides' 95 % interval ends: joint coverage at
least 90 % (Bonferroni).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .distributions import contributor_sampling, quantile_grid
from .errors import InputError, TimeLimitError
from .intervals import clopper_pearson_interval
from .stack import Stack, row_directions

#: samples per importance-sampling batch
IS_BATCH = 4000
#: failing samples an importance-sampling estimate needs before it may stop
MIN_FAILURES = 50
#: design points kept for the mixture: beta within beta_min + this
MIXTURE_SPREAD = 1.0
#: two design points are one when the cosine of the angle between them exceeds this
DISTINCT_COSINE = 0.995
#: largest stack whose SORM curvatures are computed
SORM_MAX_ROWS = 200
#: samples per level of a subset simulation run
SUBSET_SAMPLES = 2000
#: a subset simulation level's conditional probability
SUBSET_P0 = 0.1
#: fewest independent subset simulation runs of an estimate
SUBSET_RUNS = 10
#: most levels of a run (p0^50 = 1e-50: a threshold that no longer falls)
SUBSET_MAX_LEVELS = 50
#: central-difference step in standard space
STEP = 1e-4
Z95 = 1.959963984540054
SIDES = ("below", "above")
#: the confidence of each side's interval (module docstring; an exact side's interval is its
#: grid error, counted at the same confidence where intervals are combined)
SIDE_CONFIDENCE = 0.95


# --------------------------------------------------------------------------------------
# The standard space: u -> x
# --------------------------------------------------------------------------------------

class StandardSpace:
    """The map u (rows, m) -> x (rows, m) [mm] of a stack's rows (module docstring)."""

    def __init__(self, stack: Stack):
        self.stack = stack
        self.ids = stack.ids
        direction = row_directions(stack)
        self.plans = [contributor_sampling(c, d) for c, d in zip(stack.contributors, direction)]
        self.nominals = np.array([c.nominal for c in stack.contributors], dtype=float)

    @property
    def rows(self) -> int:
        return len(self.plans)

    def values(self, u: np.ndarray) -> np.ndarray:
        from scipy.special import log_ndtr, ndtr, ndtri

        u = np.asarray(u, dtype=float)
        x = np.empty_like(u)
        for j, plan in enumerate(self.plans):
            uj = u[j]
            kind = plan.kind
            if kind == "normal":
                v = uj
            elif kind == "uniform":
                v = ndtr(uj)
            elif kind == "triangular":
                v = np.where(uj < 0, -1.0 + np.sqrt(2.0 * ndtr(uj)),
                             1.0 - np.sqrt(2.0 * ndtr(-uj)))
            elif kind == "rayleigh":
                v = np.sqrt(np.maximum(-2.0 * log_ndtr(-uj), 0.0))
            elif kind == "truncated-normal":
                cut = ndtr(-plan.bound)
                low = ndtri(cut + ndtr(-np.abs(uj)) * (1.0 - 2.0 * cut))
                v = np.where(uj < 0, low, -low)
            elif kind == "quantile":
                x[j] = self.nominals[j] + np.interp(uj, quantile_grid(), plan.table.values)
                continue
            else:
                raise ValueError(f"unknown sampling kind {kind!r}")
            x[j] = self.nominals[j] + plan.offset + plan.scale * v
        return x


def _check_deadline(deadline: float | None, where: str) -> None:
    """TimeLimitError past ``deadline`` (time.time(); None: none), between batches."""
    if deadline is not None and time.time() > deadline:
        raise TimeLimitError(f"the rare-event yield reached its deadline {where}")


def model_function(stack: Stack):
    """The stack's output for values X (rows, m) [mm] -> (m,), as the Monte Carlo has it."""
    function = getattr(stack, "function", None)
    if function is not None:
        return lambda x: np.asarray(function(x), dtype=float).reshape(-1)
    return lambda x: np.asarray(stack.evaluate(np.asarray(x).T)["total"], dtype=float).reshape(-1)


class LimitState:
    """g(u) of one side (failure where g < 0), vectorised over columns of u (rows, m)."""

    def __init__(self, space: StandardSpace, output, side: str, limit: float):
        if side not in SIDES:
            raise ValueError(f"side must be one of {SIDES}, got {side!r}")
        self.space, self.output, self.side, self.limit = space, output, side, float(limit)
        self.evaluations = 0

    def __call__(self, u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        self.evaluations += u.shape[1]
        y = self.output(self.space.values(u))
        if not np.all(np.isfinite(y)):
            raise InputError([f"the model gave a non-finite output on the {self.side} side's "
                              f"rare-event search; check its domain against the bands."])
        return self.limit - y if self.side == "above" else y - self.limit


def gradient(g, u: np.ndarray, step: float = STEP) -> np.ndarray:
    """Central-difference gradient of g at u (n,), one vectorised call."""
    n = u.size
    points = np.concatenate([u[:, None] + step * np.eye(n), u[:, None] - step * np.eye(n)], axis=1)
    values = g(points)
    return (values[:n] - values[n:]) / (2.0 * step)


def hessian(g, u: np.ndarray, step: float = 1e-3) -> np.ndarray:
    """Central-difference Hessian of g at u (n,), one vectorised call of 4 n^2 points."""
    n = u.size
    eye = step * np.eye(n)
    plus = u[:, None, None] + eye[:, :, None] + eye[:, None, :]   # (n, i, j)
    minus_plus = u[:, None, None] - eye[:, :, None] + eye[:, None, :]
    plus_minus = u[:, None, None] + eye[:, :, None] - eye[:, None, :]
    minus = u[:, None, None] - eye[:, :, None] - eye[:, None, :]
    stacked = np.concatenate([a.reshape(n, -1) for a in (plus, minus_plus, plus_minus, minus)],
                             axis=1)
    values = g(stacked).reshape(4, n, n)
    h = (values[0] - values[1] - values[2] + values[3]) / (4.0 * step * step)
    return 0.5 * (h + h.T)


# --------------------------------------------------------------------------------------
# FORM and SORM
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class DesignPoint:
    """A most probable failure point of one side.

    u : ndarray (n,)  standard-normal coordinates;  beta = |u|
    values : contributor id -> value at the point [mm]: the worst credible unit
    form : Phi(-beta);  breitung, hohenbichler, tvedt : SORM (None where undefined: a
        factor 1 + beta kappa not positive, or the asymptotic formula outside [0, 1], as
        strongly negative curvatures at a small beta give; :func:`probability_or_none`)
    curvatures : the principal curvatures there [1 / standard unit]
    """

    u: np.ndarray = field(repr=False)
    beta: float
    values: dict[str, float]
    form: float
    breitung: float | None
    hohenbichler: float | None
    curvatures: tuple[float, ...] = field(repr=False)
    tvedt: float | None = None

    def to_dict(self) -> dict:
        return {"beta": self.beta, "form": self.form, "breitung": self.breitung,
                "hohenbichler": self.hohenbichler, "tvedt": self.tvedt,
                "values": dict(self.values)}


def sorm(g, u: np.ndarray) -> tuple[tuple[float, ...], float | None, float | None,
                                    float | None]:
    """(curvatures, Breitung, Hohenbichler-Rackwitz, Tvedt) at the design point u (module
    docstring)."""
    from scipy.special import log_ndtr, ndtr

    beta = float(np.linalg.norm(u))
    grad = gradient(g, u)
    norm = float(np.linalg.norm(grad))
    n = u.size
    if n == 1 or norm == 0:
        return (), float(ndtr(-beta)), float(ndtr(-beta)), float(ndtr(-beta))
    if n > SORM_MAX_ROWS:
        return (), None, None, None
    normal = -grad / norm
    # orthonormal basis whose last vector is the normal (QR of [normal, I])
    q, _ = np.linalg.qr(np.column_stack([normal, np.eye(n)[:, :n - 1]]))
    basis = np.column_stack([q[:, 1:], q[:, 0]])
    rotated = basis.T @ hessian(g, u) @ basis
    kappa = np.linalg.eigvalsh(rotated[:n - 1, :n - 1] / norm)
    # phi(beta) / Phi(-beta), through log Phi (no underflow at large beta)
    pdf_ratio = math.exp(-0.5 * beta * beta - 0.5 * math.log(2.0 * math.pi)
                         - float(log_ndtr(-beta)))
    base = float(ndtr(-beta))

    def product(scale: float) -> float | None:
        factors = 1.0 + scale * kappa
        return (None if np.any(factors <= 0)
                else probability_or_none(base / float(np.sqrt(np.prod(factors)))))

    return (tuple(float(k) for k in kappa), product(beta), product(pdf_ratio),
            tvedt(beta, kappa))


def tvedt(beta: float, kappa: np.ndarray) -> float | None:
    """Tvedt's three-term SORM at reliability index beta with principal curvatures kappa
    (module docstring); None where a real factor is not positive or the sum is outside
    [0, 1] (:func:`probability_or_none`)."""
    from scipy.special import ndtr

    kappa = np.asarray(kappa, dtype=float)
    if np.any(1.0 + beta * kappa <= 0) or np.any(1.0 + (beta + 1.0) * kappa <= 0):
        return None
    tail = float(ndtr(-beta))
    pdf = math.exp(-0.5 * beta * beta) / math.sqrt(2.0 * math.pi)
    at_beta = float(np.prod((1.0 + beta * kappa) ** -0.5))
    at_next = float(np.prod((1.0 + (beta + 1.0) * kappa) ** -0.5))
    at_complex = float(np.prod((1.0 + (beta + 1j) * kappa.astype(complex)) ** -0.5).real)
    a1 = tail * at_beta
    a2 = (beta * tail - pdf) * (at_beta - at_next)
    a3 = (beta + 1.0) * (beta * tail - pdf) * (at_beta - at_complex)
    return probability_or_none(a1 + a2 + a3)


def probability_or_none(value: float) -> float | None:
    """A SORM approximation where it is a probability, None outside [0, 1]: the asymptotic
    formulas hold as beta grows; at a small beta with strongly negative curvatures (a failure
    region curved round the origin) they leave [0, 1] and say nothing."""
    return value if 0.0 <= value <= 1.0 else None


def design_points(limit_state: LimitState, rng: np.random.Generator,
                  starts: int = 6) -> list[DesignPoint]:
    """The side's design points, most probable first (module docstring: FORM); [] if none."""
    from scipy.optimize import minimize
    from scipy.special import ndtr

    n = limit_state.space.rows
    origin = np.zeros(n)
    g0 = float(limit_state(origin[:, None])[0])
    grad0 = gradient(limit_state, origin)
    scale = float(np.linalg.norm(grad0)) or 1.0
    beta_lin = max(g0 / scale, 0.5)

    def g(u):
        return float(limit_state(u[:, None])[0]) / scale

    def jac(u):
        return gradient(limit_state, u) / scale

    guesses = [beta_lin * (-grad0 / scale)] if np.any(grad0) else []
    for _ in range(starts):
        d = rng.standard_normal(n)
        guesses.append(beta_lin * d / np.linalg.norm(d))
    found: list[np.ndarray] = []
    for start in guesses:
        result = minimize(lambda u: 0.5 * float(u @ u), start, jac=lambda u: u, method="SLSQP",
                          constraints=[{"type": "ineq", "fun": lambda u: -g(u),
                                        "jac": lambda u: -jac(u)}],
                          options={"maxiter": 200, "ftol": 1e-10})
        u = result.x
        if abs(g(u)) > 1e-5 * max(1.0, float(np.linalg.norm(u))):
            continue  # not on the limit surface: a failed start
        found.append(u)
    if not found:
        return []
    found.sort(key=lambda u: float(np.linalg.norm(u)))
    kept: list[np.ndarray] = []
    best = float(np.linalg.norm(found[0]))
    for u in found:
        b = float(np.linalg.norm(u))
        if b > best + MIXTURE_SPREAD:
            break
        if all(float(u @ k) / (b * float(np.linalg.norm(k)) or 1.0) < DISTINCT_COSINE
               for k in kept):
            kept.append(u)
    points = []
    for u in kept:
        beta = float(np.linalg.norm(u))
        x = limit_state.space.values(u[:, None])[:, 0]
        curvatures, breitung, hohenbichler, tvedt_ = sorm(limit_state, u)
        points.append(DesignPoint(u, beta, dict(zip(limit_state.space.ids, map(float, x))),
                                  float(ndtr(-beta)), breitung, hohenbichler, curvatures,
                                  tvedt_))
    return points


# --------------------------------------------------------------------------------------
# Estimates
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SideEstimate:
    """The failure probability of one side of the window.

    method : 'exact', 'monte-carlo', 'importance-sampling' or 'subset-simulation'
    estimate : P(fail on this side);  interval : its 95 % interval (module docstring)
    samples : model evaluations spent on the estimate (0 for the exact method)
    failures : failing samples (subset simulation: of its runs' last levels)
    effective_samples : importance sampling's effective sample size of the failures
    reached : whether the interval reached the relative half-width asked for
    design_points : most probable first (FORM / SORM beside the estimate)
    """

    side: str
    method: str
    estimate: float
    interval: tuple[float, float]
    samples: int = 0
    failures: int = 0
    effective_samples: float | None = None
    reached: bool = True
    design_points: tuple[DesignPoint, ...] = ()

    @property
    def ppm(self) -> float:
        return 1e6 * self.estimate

    @property
    def relative_half_width(self) -> float:
        if self.estimate <= 0:
            return math.inf
        return 0.5 * (self.interval[1] - self.interval[0]) / self.estimate

    def to_dict(self) -> dict:
        return {"method": self.method, "estimate": self.estimate, "ppm": self.ppm,
                "interval": list(self.interval), "samples": self.samples,
                "failures": self.failures, "effective_samples": self.effective_samples,
                "reached": self.reached,
                "design_points": [p.to_dict() for p in self.design_points]}


def importance_sampling(limit_state: LimitState, points: list[DesignPoint],
                        rng: np.random.Generator, *, relative_width: float = 0.2,
                        max_samples: int = 2_000_000,
                        deadline: float | None = None) -> SideEstimate:
    """Importance sampling around ``points`` (module docstring) until the relative 95 %
    half-width is under ``relative_width`` or ``max_samples`` are drawn; past ``deadline``
    (time.time()) no further batch starts: TimeLimitError."""
    from scipy.special import logsumexp

    if not points:
        raise ValueError("importance sampling needs at least one design point")
    centres = np.array([p.u for p in points])                    # (k, n)
    logw = np.array([math.log(max(p.form, 1e-300)) for p in points])
    logw -= logsumexp(logw)
    half_norms = 0.5 * np.sum(centres * centres, axis=1)
    n = centres.shape[1]
    total = total_sq = 0.0
    count = failures = 0
    reached = False
    while count < max_samples:
        _check_deadline(deadline, f"in the {limit_state.side} side's importance sampling")
        size = min(IS_BATCH, max_samples - count)
        component = rng.choice(len(points), size=size, p=np.exp(logw))
        u = rng.standard_normal((n, size)) + centres[component].T
        # log phi(u) - log q(u) = -logsumexp_k(log w_k + u . u*_k - |u*_k|^2 / 2)
        log_ratio = -logsumexp(logw[:, None] + centres @ u - half_norms[:, None], axis=0)
        fail = limit_state(u) < 0
        weights = np.where(fail, np.exp(log_ratio), 0.0)
        total += float(weights.sum())
        total_sq += float(np.sum(weights * weights))
        count += size
        failures += int(fail.sum())
        mean = total / count
        variance = max(total_sq / count - mean * mean, 0.0) * count / max(count - 1, 1)
        half = Z95 * math.sqrt(variance / count)
        if failures >= MIN_FAILURES and mean > 0 and half <= relative_width * mean:
            reached = True
            break
    mean = total / count
    variance = max(total_sq / count - mean * mean, 0.0) * count / max(count - 1, 1)
    half = Z95 * math.sqrt(variance / count)
    effective = total * total / total_sq if total_sq > 0 else 0.0
    return SideEstimate(limit_state.side, "importance-sampling", mean,
                        (max(mean - half, 0.0), mean + half), count, failures, effective,
                        reached, tuple(points))


def _subset_run(limit_state: LimitState, rng: np.random.Generator, samples: int,
                p0: float) -> tuple[float, int, int, bool]:
    """One subset simulation run (module docstring): (estimate, evaluations, failing samples
    of its last level, converged)."""
    n = limit_state.space.rows
    seeds = max(int(round(p0 * samples)), 1)
    length = samples // seeds
    u = rng.standard_normal((n, samples))
    g = limit_state(u)
    evaluations, probability = samples, 1.0
    previous = math.inf
    for _ in range(SUBSET_MAX_LEVELS):
        order = np.argsort(g, kind="stable")
        threshold = g[order[seeds - 1]]
        if threshold < 0:
            return probability * float(np.mean(g < 0)), evaluations, int(np.sum(g < 0)), True
        if threshold >= previous:
            break  # the threshold no longer falls: a plateau of g
        previous = threshold
        probability *= seeds / g.size
        current, current_g = u[:, order[:seeds]], g[order[:seeds]]
        states, values = [current], [current_g]
        for _ in range(length - 1):
            proposal = current + rng.standard_normal(current.shape)
            # phi(xi) / phi(u) per coordinate
            keep = rng.random(current.shape) < np.exp(0.5 * (current * current
                                                           - proposal * proposal))
            candidate = np.where(keep, proposal, current)
            candidate_g = limit_state(candidate)
            evaluations += seeds
            inside = candidate_g <= threshold
            current = np.where(inside, candidate, current)
            current_g = np.where(inside, candidate_g, current_g)
            states.append(current)
            values.append(current_g)
        u, g = np.concatenate(states, axis=1), np.concatenate(values)
    return probability * float(np.mean(g < 0)), evaluations, int(np.sum(g < 0)), False


def subset_simulation(limit_state: LimitState, rng: np.random.Generator, *,
                      relative_width: float = 0.2, max_samples: int = 2_000_000,
                      samples: int = SUBSET_SAMPLES, p0: float = SUBSET_P0,
                      design_points: tuple[DesignPoint, ...] = (),
                      deadline: float | None = None) -> SideEstimate | None:
    """Subset simulation (module docstring): the mean of independent runs and its Student t
    95 % interval, runs added until the relative half-width is under ``relative_width`` (at
    least :data:`SUBSET_RUNS`) or ``max_samples`` evaluations are spent. None where a run
    reaches no failure (:data:`SUBSET_MAX_LEVELS` levels, or a threshold that stops
    falling): no estimate, and no interval to give."""
    from scipy.stats import t as student

    estimates: list[float] = []
    spent = failures = 0
    reached = False
    while True:
        _check_deadline(deadline, f"in the {limit_state.side} side's subset simulation")
        p, evaluations, failing, done = _subset_run(limit_state, rng, samples, p0)
        if not done:
            return None
        estimates.append(p)
        spent += evaluations
        failures += failing
        runs = len(estimates)
        mean = float(np.mean(estimates))
        half = (float(student.ppf(0.975, runs - 1)) * float(np.std(estimates, ddof=1))
                / math.sqrt(runs)) if runs > 1 else math.inf
        if runs >= SUBSET_RUNS and mean > 0 and half <= relative_width * mean:
            reached = True
            break
        if spent >= max_samples and runs >= 2:
            break
    return SideEstimate(limit_state.side, "subset-simulation", mean,
                        (max(mean - half, 0.0), mean + half), spent, failures, None, reached,
                        tuple(design_points))


@dataclass(frozen=True)
class RareYield:
    """A window's yield from its two sides' failure probabilities.

    method : how the sides were estimated (one method, or per side, e.g. 'monte-carlo /
             importance-sampling'); note : why (the automatic choice, said)
    yield_, interval : 1 - below - above and its interval (module docstring: >= 90 % joint)
    """

    below: SideEstimate
    above: SideEstimate
    note: str

    @property
    def method(self) -> str:
        methods = {self.below.method, self.above.method}
        if len(methods) == 1:
            return self.below.method
        return f"{self.below.method} / {self.above.method}"

    @property
    def yield_(self) -> float:
        return 1.0 - self.below.estimate - self.above.estimate

    @property
    def interval(self) -> tuple[float, float]:
        return (max(0.0, 1.0 - self.below.interval[1] - self.above.interval[1]),
                min(1.0, 1.0 - self.below.interval[0] - self.above.interval[0]))

    @property
    def ppm_below(self) -> float:
        return self.below.ppm

    @property
    def ppm_above(self) -> float:
        return self.above.ppm

    @property
    def design_point(self) -> dict[str, float] | None:
        """The worst credible unit: the most probable failure point of the likelier side."""
        side = max((self.below, self.above), key=lambda s: s.estimate)
        return dict(side.design_points[0].values) if side.design_points else None

    def to_dict(self) -> dict:
        return {"method": self.method, "yield": self.yield_, "interval": list(self.interval),
                "ppm_below": self.ppm_below, "ppm_above": self.ppm_above,
                "design_point": self.design_point, "note": self.note,
                "below": self.below.to_dict(), "above": self.above.to_dict()}


#: the methods of a side (SideEstimate.method) in words, for the report and the workbook
METHOD_NAMES = {"exact": "exact convolution", "monte-carlo": "plain Monte Carlo",
                "importance-sampling": "importance sampling",
                "subset-simulation": "subset simulation"}


def method_words(method: str | None) -> str:
    """A RareYield.method ('monte-carlo / importance-sampling') in words."""
    return " / ".join(METHOD_NAMES.get(m, m) for m in str(method or "").split(" / ") if m)


def method_of_words(words: str | None) -> str | None:
    """The RareYield.method that :func:`method_words` wrote as ``words`` (a results workbook
    read back); None for words it does not write."""
    keys = {name: key for key, name in METHOD_NAMES.items()}
    parts = [keys.get(part.strip()) for part in str(words or "").split(" / ")]
    return " / ".join(parts) if parts and None not in parts else None


def band_position(value: float, nominal: float, lower: float, upper: float) -> float | None:
    """Where a design point's ``value`` [mm] (the row's nominal plus a deviation) sits in the
    row's band ``lower`` .. ``upper`` (deviations from ``nominal`` [mm]): 0 at the lower end,
    1 at the upper, outside [0, 1] outside the band; None for a band of no width."""
    if not upper > lower:
        return None
    return (value - nominal - lower) / (upper - lower)


def _exact_sides(stack: Stack, lower: float, upper: float) -> RareYield:
    from .exact import exact_yield

    result = exact_yield(stack, lower, upper)
    half = result.error_estimate + result.points * 2.0 ** -52
    sides = [SideEstimate(side, "exact", p, (max(p - half, 0.0), p + half))
             for side, p in (("below", result.below_lower), ("above", result.above_upper))]
    return RareYield(*sides, "linear stack: the exact convolution (tolalloc.exact), interval "
                             "+- its grid error estimate and round-off")


def samples_anyway(stack: Stack, *, pilot: int = 100_000, starts: int = 6) -> int:
    """The model evaluations :func:`rare_yield` makes on ``stack`` whatever it finds: none for
    the exact convolution of a linear stack; else the pilot, and per side one gradient
    (2 n + 1 points) per start of the design-point search (``starts`` and the linearised
    one), the SORM Hessian of one design point (4 n^2, up to :data:`SORM_MAX_ROWS` rows) and
    one importance-sampling batch. What it spends beyond that (the pilot extended, more
    batches, subset simulation; at most about ``max_samples`` a method and side) depends on
    what it finds and is bounded by the run's deadline instead."""
    if getattr(stack, "function", None) is None and stack.root_rows.size == 0:
        return 0
    n = len(stack.contributors)
    per_side = (starts + 1) * (2 * n + 1) + (4 * n * n if n <= SORM_MAX_ROWS else 0) + IS_BATCH
    return pilot + 2 * per_side


def rare_yield(stack: Stack, lower_limit: float, upper_limit: float, rng: np.random.Generator,
               *, relative_width: float = 0.2, pilot: int = 100_000,
               max_samples: int = 2_000_000, starts: int = 6,
               deadline: float | None = None) -> RareYield:
    """Per-side failure probabilities of the window, each to ``relative_width`` (relative 95 %
    half-width) where the budget allows, the method chosen as the module docstring says.
    deadline : time.time() after which no further batch of samples starts (TimeLimitError;
    None: none)."""
    if not (math.isfinite(lower_limit) and math.isfinite(upper_limit)
            and lower_limit <= upper_limit):
        raise InputError(f"the limits must be finite with lower <= upper, got lower_limit="
                         f"{lower_limit!r}, upper_limit={upper_limit!r}; swap or correct them.")
    if stack.correlation is not None:
        raise InputError("the rare-event yield (FORM / SORM / importance sampling) maps "
                         "independent rows to standard normal space, and this stack correlates "
                         "rows (the Correlation sheet or a Correlation group): run without "
                         "rare_yield; the Monte Carlo draws the correlated rows through a "
                         "Gaussian copula.")
    if getattr(stack, "function", None) is None and stack.root_rows.size == 0:
        return _exact_sides(stack, lower_limit, upper_limit)
    space = StandardSpace(stack)
    output = model_function(stack)
    counts = {"below": 0, "above": 0}
    drawn = 0

    def draw(size: int) -> None:
        nonlocal drawn
        for start in range(0, size, pilot):
            _check_deadline(deadline, "in its plain Monte Carlo")
            y = output(space.values(rng.standard_normal((space.rows, min(pilot, size - start)))))
            counts["below"] += int(np.sum(y < lower_limit))
            counts["above"] += int(np.sum(y > upper_limit))
        drawn += size

    draw(pilot)
    # the plain Monte Carlo the observed rates need for the target (docstring), 50 % spare
    needed = [math.ceil(1.5 * (Z95 / relative_width) ** 2 * (drawn - k) / k)
              for k in counts.values() if k]
    needed = max((n for n in needed if n <= max_samples), default=0)
    if needed > drawn:
        draw(needed - drawn)
    pilot = drawn
    sides, reasons = [], []
    for side, limit in (("below", lower_limit), ("above", upper_limit)):
        k = counts[side]
        low, high = clopper_pearson_interval(k, pilot)
        p = k / pilot
        limit_state = LimitState(space, output, side, limit)
        points = design_points(limit_state, rng, starts)
        if k and 0.5 * (high - low) <= relative_width * p:
            sides.append(SideEstimate(side, "monte-carlo", p, (low, high), pilot, k,
                                      design_points=tuple(points)))
            reasons.append(f"{side}: plain Monte Carlo ({k} failures in {pilot} samples, "
                           f"Clopper-Pearson half-width under {relative_width:.0%})")
            continue
        estimate = None
        if len(points) == 1:
            estimate = importance_sampling(limit_state, points, rng,
                                           relative_width=relative_width,
                                           max_samples=max_samples, deadline=deadline)
            if estimate.reached:
                sides.append(estimate)
                reasons.append(f"{side}: importance sampling ({k} failures in the "
                               f"{pilot}-sample pilot), 1 design point, beta "
                               f"{points[0].beta:.3f}")
                continue
            why = (f"importance sampling around the design point did not reach the "
                   f"{relative_width:.0%} target in {estimate.samples} samples")
        elif points:
            why = (f"{len(points)} design points: a failure region in pieces, or curved round "
                   f"the origin, which a mixture may cover poorly")
        else:
            why = "no design point found"
        subset = subset_simulation(limit_state, rng, relative_width=relative_width,
                                   max_samples=max_samples, design_points=tuple(points),
                                   deadline=deadline)
        if subset is not None:
            sides.append(subset)
            reasons.append(f"{side}: subset simulation ({k} failures in the {pilot}-sample "
                           f"pilot; {why}), the mean of independent runs with its t interval"
                           + ("" if subset.reached else
                              f"; the {relative_width:.0%} target was not reached in "
                              f"{subset.samples} samples"))
            continue
        if points:
            if estimate is None:
                estimate = importance_sampling(limit_state, points, rng,
                                               relative_width=relative_width,
                                               max_samples=max_samples, deadline=deadline)
            sides.append(estimate)
            reasons.append(f"{side}: importance sampling ({k} failures in the {pilot}-sample "
                           f"pilot; {why}, and subset simulation reached no failure), "
                           f"{len(points)} design point(s), beta {points[0].beta:.3f}"
                           + ("" if estimate.reached else
                              f"; the {relative_width:.0%} target was not reached in "
                              f"{estimate.samples} samples"))
            continue
        sides.append(SideEstimate(side, "monte-carlo", p, (low, high), pilot, k,
                                  reached=False))
        reasons.append(f"{side}: no design point found, and subset simulation reached no "
                       f"failure; plain Monte Carlo ({k} failures in {pilot} samples), interval "
                       f"wider than asked")
    return RareYield(sides[0], sides[1], "; ".join(reasons))
