"""Tolerance allocation against the output window (paper 4.2; README, "Allocation, profile
and yield").

Every free contributor j (not locked, not inside the stage-1 root term, non-zero
sensitivity, an envelope wider than zero) gets a new deviation band [l_j, u_j]  [mm]
inside its envelope (``envelope_lower`` / ``envelope_upper``; the current band where they
are blank, so a band may then only tighten) and no narrower than ``min_width``. The other
rows keep their bands; their worst-case range, mean and variance enter as constants.

Criteria (the output is base + sum_j a_j (nominal_j + x_j) + root term, ``tolalloc.stack``):

* ``worst-case``: the worst-case min and max of the output stay inside
  [lower_limit, upper_limit] (Drake, *Dimensioning and Tolerancing Handbook*, ch. 9).
* ``statistical``: mean -+ z sigma inside the window, sigma_j = f_j w_j with f_j = sigma/width
  of the row's distribution (``tolalloc.distributions.moments``: 1/sqrt(12) uniform, 1/6
  normal, 1/sqrt(24) triangular), the mean linear in the band; a second-order cone.
  z = Phi^-1((1 + p) / 2) when both limits are finite (conservative: each tail <= (1-p)/2),
  z = Phi^-1(p) when one limit is infinite; p = ``yield_target``.

Methods:

* ``least-cost``: minimise sum_j C_j(w_j); C = A + B / w^k (``reciprocal-power``; k = 1
  reciprocal, k = 2 Spotts) or C = A + B exp(-w / tau) (``exponential``), w in the row's unit
  (Chase & Parkinson, "A survey of research in the application of tolerance analysis to
  the design of mechanical assemblies", Res. Eng. Design 3, 1991). Solved exactly by the
  KKT conditions (:func:`closed_form.least_cost_widths`, solver ``closed-form``) wherever
  they reduce to one multiplier: always for the worst case, and for the statistical
  criterion when no free row shifts its mean inside its band. A statistical problem with mean shifts (Cp/Cpk,
  Rayleigh) goes to Clarabel (power / exponential cones). The cost fixes the widths only;
  among the optimal positions the bands are then placed closest to their current centres
  (:func:`closed_form.place`).
* ``min-change``: minimise sum_j (a_j (l_j - l0_j))^2 + (a_j (u_j - u0_j))^2; a QP (OSQP) with
  the worst-case criterion, a cone programme (Clarabel) with the statistical one.
* ``proportional``: one common scale t on every free width, w_j = t w0_j, centres fixed; the
  largest t that meets the window (widths clipped to min width and envelope).
* ``equal-effect``: every free row the same share e of the budget, |a_j| w_j = e
  (worst case) or |a_j| f_j w_j = e (statistical), centres fixed; the largest such e.
* ``centering``: widths fixed, bands moved inside their envelopes so that the output range
  (worst case, or mean -+ z sigma) sits in the middle of the window: maximise the smaller
  of the lower margin (output min - lower_limit) and the upper margin (upper_limit - output
  max). With the widths fixed both margins move one for one with S = sum_j a_j c_j, so this
  LP is the 1-D choice S = the window-centring S clipped to the reach of the envelopes
  (:func:`closed_form.centring_sum`); the bands are then placed closest to their current centres. A
  one-sided window has one margin, pushed as far as the envelopes allow.

The closed form (worst case). With S eliminated, the window and the envelopes require only
sum_j |a_j| w_j <= W = min(U', Q0) - max(L', P0) (U' = U - fixed max - sum a n, L' likewise,
[P0, Q0] the S the envelopes reach at zero width): a separable convex cost under one linear
constraint. KKT: -C_j'(w_j) = kappa |a_j| on the rows strictly inside [min width, envelope],
so w_j(kappa) = clip((k B'_j / (kappa |a_j|))^(1/(k+1))) or clip(tau_j ln(B_j / (tau_j kappa
|a_j|))), and sum |a_j| w_j(kappa) = W fixes kappa: a monotone 1-D root, found by Brent's
method on ln kappa inside an exact bracket (every row at its envelope / its min width), O(n)
per step. Statistical without mean shifts: sigma(w) <= (U - L) / 2z (C1) and z sigma(w) +
sum |a_j| w_j / 2 <= D = min(Q0 - L'', U'' - P0) (C2, the envelopes' reach; L'', U'' the limits
less the fixed mean). -C_j'(w_j) = p (a_j f_j)^2 w_j + q |a_j| with p, q >= 0 from the
multipliers; C1 alone binding (q = 0) is a 1-D root in p; C2 binding is a 1-D root in sigma
(each step a 1-D root in q, rows solved by Newton's method in ln w, which converges
monotonically because the per-row residual is concave in ln w); C1 and C2 both binding is a
1-D root in p / q of the same kind. Each branch is checked against the other constraint,
so the first branch whose conditions hold is the optimum (the problem is convex).

The cvxpy problems (imported only when a run needs one) work in scaled variables
l = envelope_lower + s (lambda), u = envelope_lower + s (upsilon), s = the current width (the
envelope width where that is 0), so every variable is of order 1, and the output
constraints are divided by the current free worst-case span. A solver that stops without
an optimum (Clarabel's InsufficientProgress on large worst-case problems, for one) is not
the end: the next of Clarabel, Clarabel with relaxed settings and SCS is tried, each
solution verified with numpy, and only when all fail is an AllocationError raised, saying
which solver said what.

Feasibility is decided before solving, exactly: shrinking a band about its mean never
leaves the envelope and never widens the output, so the window can be met if and only if
it can be met with every free row at its minimum width, and with the widths fixed only
S = sum_j a_j c_j (c_j = band centre) matters, a one-dimensional check. Every solution is
verified afterwards with ``tolalloc.stack.worst_case`` / ``analyse`` on the allocated stack.

The package's modules, bottom up: ``result`` (what an allocation returns), ``problem`` (the
problem data, built once by :func:`~tolalloc.allocation.problem.prepare`), ``closed_form``
(the closed forms and the placement), ``diagnostics`` (feasibility and its message),
``conic`` (the cvxpy statement), ``verify`` (the numpy check), ``solve`` (the solver runs,
their status words and fallbacks), ``methods`` (:func:`allocate`) and ``joint`` (one
allocation for several outputs at once, :func:`allocate_outputs`, its own docstring).
"""
from .diagnostics import LISTED_ROWS
from .joint import JOINT_METHODS, JointAllocation, OutputAchieved, allocate_outputs
from .methods import LIMIT_TOLERANCE, allocate
from .problem import coverage_factor, row_cost, window_size
from .result import (AT_LIMITS, COST_MODELS, CRITERIA, METHODS, AllocatedRow, AllocationResult,
                     allocated_stack)
from .solve import SOLVER_MARGIN
from .verify import VERIFY_TOLERANCE

__all__ = ["METHODS", "CRITERIA", "COST_MODELS", "AT_LIMITS", "VERIFY_TOLERANCE", "SOLVER_MARGIN",
           "LIMIT_TOLERANCE", "LISTED_ROWS", "AllocatedRow", "AllocationResult", "coverage_factor",
           "row_cost", "allocated_stack", "allocate", "JOINT_METHODS", "JointAllocation", "OutputAchieved",
           "allocate_outputs", "window_size"]
