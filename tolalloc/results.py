"""What a run computed: :class:`RunResult` and the sides of mean shifts of unknown
direction (:class:`SideResult`, :class:`ShiftSides`).

:func:`tolalloc.pipeline.run` makes them; the report, the verdict, the writer and the API
read them. A run's messages (:class:`tolalloc.document.Message`) have a level: an error
of the design (e.g. a nominal interference) or a warning.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from . import rv
from .document import ERROR, WARNING, Message
from .outputs import JointYield, joint_failure_bounds
from .project import Project
from .rare import SIDE_CONFIDENCE
from .stack import Stack, StackResult

if TYPE_CHECKING:  # the heavy modules load only when a run needs them
    from .allocation import AllocationResult, JointAllocation
    from .exact import ExactResult
    from .montecarlo import MonteCarloResult, StaggerDesign
    from .profile import PaperComparison, ProfileResult

@dataclass(frozen=True)
class SideResult:
    """One side of the unknown mean shifts, on the bands the run reports (allocated or not).

    side : +1 (each unknown shift toward the end of its band that raises the output) or -1
    """

    side: float
    evaluation: StackResult
    monte_carlo: MonteCarloResult | None = None
    exact: ExactResult | None = None

    @property
    def label(self) -> str:
        return "toward higher output" if self.side > 0 else "toward lower output"

    @property
    def simulated_yield(self) -> float | None:
        """The Monte Carlo yield the verdict reads (the staggered one when set), or None."""
        if self.monte_carlo is None:
            return None
        simulated = self.monte_carlo.stagger or self.monte_carlo
        return simulated.yield_

    def to_dict(self) -> dict:
        statistical = self.evaluation.statistical
        document = {"side": self.side, "label": self.label, "mean": self.evaluation.rss_mean,
                    "sigma": self.evaluation.rss_sigma, "cpk": statistical["cpk"],
                    "predicted_yield": statistical["predicted_yield"]}
        if self.monte_carlo is not None:
            simulated = self.monte_carlo.stagger or self.monte_carlo
            document.update(monte_carlo_yield=simulated.yield_,
                            monte_carlo_yield_ci95=list(simulated.yield_ci95))
        if self.exact is not None:
            document["exact_yield"] = self.exact.yield_
        return document


@dataclass(frozen=True)
class ShiftSides:
    """Both sides of the mean shifts of unknown direction and which one is reported.

    rows : the rows with a shift of unknown direction
    sides : (+1 side, -1 side) on the reported bands
    reported : the side the run reports (the worse)
    basis : what decided it ('monte-carlo', 'exact', 'cpk', 'predicted-yield' or 'tie')
    allocation_side : the side the allocation was made on (None without one)
    submitted_side : the side the verdict of the workbook bands as submitted is judged on
        (their own worse side where an allocation succeeded, else ``reported``)
    """

    rows: tuple[str, ...]
    sides: tuple[SideResult, ...]
    reported: float
    basis: str
    allocation_side: float | None = None
    submitted_side: float | None = None

    def side(self, value: float) -> SideResult:
        return next(s for s in self.sides if s.side == value)

    def to_dict(self) -> dict:
        return {"rows": list(self.rows), "reported": self.reported,
                "reported_label": self.side(self.reported).label, "basis": self.basis,
                "allocation_side": self.allocation_side, "submitted_side": self.submitted_side,
                "sides": [s.to_dict() for s in self.sides]}


@dataclass(frozen=True)
class RunResult:
    """Everything one run computed, for the report, the JSON and the writer.

    With mean shifts of unknown direction, ``stack``, ``evaluation``, the allocated stack and
    evaluation, ``monte_carlo`` and ``exact`` are the reported (worse) side's and
    ``shift_sides`` holds both. ``first_contact`` compares the linear stage 2 with the
    first-contact model on the reported bands (RV model only). ``formula`` is the nonlinear
    analysis of the workbook's bands (formula model only: true and linearised worst case,
    second-order mean; tolalloc.nonlinear.FormulaAnalysis).

    ``submitted`` is the workbook's bands as submitted, for their own verdict
    (tolalloc.verdict): where an allocation succeeded, their own Monte Carlo with the same
    seed and streams (and the exact method where asked), so the two designs are compared on
    the same random numbers, and with mean shifts of unknown direction on their own worse
    side (which may differ from the allocated bands'; a warning says so); otherwise the
    reported side's evaluation, ``monte_carlo`` and ``exact`` themselves. ``measured`` is set
    by :func:`tolalloc.measured.attach_measured` after the run (a Measurements sheet,
    measurement files of a batch).
    """

    project: Project
    stack: Stack
    evaluation: StackResult
    messages: tuple[Message, ...] = ()
    profile: ProfileResult | None = None
    profile_comparison: PaperComparison | None = None
    allocation: AllocationResult | None = None
    allocated_stack: Stack | None = None
    allocated_evaluation: StackResult | None = None
    seed: int | None = None
    samples: int | None = None
    monte_carlo: MonteCarloResult | None = None
    exact: ExactResult | None = None
    stagger_design: StaggerDesign | None = None
    shift_sides: ShiftSides | None = None
    first_contact: rv.FirstContactCheck | None = None
    formula: object = None
    submitted: SideResult | None = None
    #: the measured parts (tolalloc.measured.MeasuredResult: capability, as-measured yield)
    measured: object = None
    #: the reported side's ppm-level yield per window side (tolalloc.rare.RareYield), when asked
    rare_yield: object = None
    #: the reported bands' Sobol indices (tolalloc.sensitivity.Sensitivity), when asked
    sensitivity: object = None
    #: the yield of the submitted bands scaled, a top row halved, an allocated row alone
    #: (tolalloc.whatif.WhatIf)
    what_if: object = None

    @property
    def errors(self) -> tuple[str, ...]:
        """The texts of the messages of level error (errors of the design)."""
        return tuple(m.text for m in self.messages if m.level == ERROR)

    @property
    def warnings(self) -> tuple[str, ...]:
        """The texts of the messages of level warning."""
        return tuple(m.text for m in self.messages if m.level == WARNING)

    @property
    def submitted_evaluation(self) -> StackResult:
        return self.submitted.evaluation if self.submitted is not None else self.evaluation

    @property
    def submitted_monte_carlo(self) -> MonteCarloResult | None:
        return self.submitted.monte_carlo if self.submitted is not None else self.monte_carlo

    @property
    def submitted_exact(self) -> ExactResult | None:
        return self.submitted.exact if self.submitted is not None else self.exact

    @property
    def bands(self) -> str:
        """Which bands the yield describes: 'allocated' where allocation succeeded (the
        pipeline then simulates those), else 'workbook'."""
        return "allocated" if self.allocated_stack is not None else "workbook"

    @property
    def exit_code(self) -> int:
        """0, or 3 when an allocation was asked for and found infeasible."""
        return 3 if self.allocation is not None and self.allocation.status != "optimal" else 0


@dataclass(frozen=True)
class OutputsRunResult:
    """A run of a workbook with an Outputs sheet (:func:`tolalloc.pipeline.run_outputs`).

    outputs : (name, RunResult) per output in the sheet's order: each output's own run, as
        if it were a workbook of its own (tolalloc.project.output_project), on the final bands
    stack : the shared stack with the final bands (allocated where the joint allocation
        succeeded, else the workbook's)
    joint : the Monte Carlo joint yield over the shared rows (tolalloc.outputs.joint_yield)
    joint_exact : the exact joint yield where every row is normal, else None
    allocation : the joint allocation (tolalloc.allocation.allocate_outputs; of formula outputs
        tolalloc.formula_model.allocate_outputs, verified on the formulas), None when the
        Settings' method is none
    messages : what the run has to say about the outputs together (warnings)
    """

    project: Project
    outputs: tuple[tuple[str, RunResult], ...]
    stack: Stack
    joint: JointYield
    joint_exact: JointYield | None = None
    allocation: JointAllocation | None = None
    messages: tuple[Message, ...] = ()

    @property
    def warnings(self) -> tuple[str, ...]:
        return tuple(m.text for m in self.messages if m.level == WARNING)

    @property
    def joint_rare(self):
        """Bounds on the joint failure rate from every output's rare-event yield
        (tolalloc.outputs.JointFailureBounds), None unless every output has one."""
        rares = {name: single.rare_yield for name, single in self.outputs}
        if not rares or any(r is None for r in rares.values()):
            return None
        return joint_failure_bounds(rares, SIDE_CONFIDENCE)

    @property
    def exit_code(self) -> int:
        """0, or 3 when the joint allocation was asked for and found infeasible."""
        return 3 if self.allocation is not None and self.allocation.status != "optimal" else 0
