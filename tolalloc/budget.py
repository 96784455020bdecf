"""How long a run's Monte Carlo will take, measured before it starts, and the limit it keeps.

The Monte Carlo's time is linear in its samples: chunks of :data:`tolalloc.montecarlo.CHUNK`
samples, each the same work (draw every row, evaluate the model, count, add to the
histograms). Its cost per sample depends on the model (a linear stack's product, the RV
model's root term, a formula model's compiled expression, which may be anything) and on the
machine and its load, so it is measured, not assumed: a pilot runs the model's own plan
(:func:`tolalloc.montecarlo.plan_simulation`: the same rows, stagger outputs and variance
shares as the run) here, now, on one core.

* First one block (the sampler's block, at most 8,192 samples) is timed, twice (the first
  also pays one-time costs: 14 ms instead of 0.3 ms measured once). Where a chunk at
  that rate would take more than :data:`PILOT_SECONDS`, the model's own cost dominates
  every fixed cost and that rate is the estimate's (a slow formula is never run for more
  than one block before the limit is applied).
* Otherwise chunk 0 of a two-chunk plan is timed three times and the fastest taken (the
  first run pays for its buffers' first touch of memory, any run for another process taking
  the core). A chunk is the run's own unit, so its time includes the per-chunk counting and
  summing (a plan of one chunk would keep its samples for exact percentiles: slower).

On the RV sample the estimate came to 0.7-1.0 of the time of a 10^7-sample run on one
thread, the machine shared with other work (README, Untrusted workbooks).

The estimate is then ``runs * samples / rate / workers``: ``runs`` the Monte Carlo runs the
pipeline makes (:func:`monte_carlo_runs`: each side of an unknown mean shift; with an
allocation, the allocated bands and the bands as submitted, counted whether or not the
allocation succeeds; the stagger design), ``workers`` the threads or processes that run the
chunks, each assumed to get a core of its own; the default threads of this process get only
the cores the one-minute load average leaves free (cores - load + 1, the pilot itself being
the 1; at least one: on the 2-core machine of the README at load 5, 2 threads ran the RV
sample's Monte Carlo in 0.9 of one thread's time). A machine that gets busier during the run runs longer, and is then
stopped by the deadline below. The what-if's Monte Carlo points (:func:`tolalloc.whatif.monte_carlo_points`, of at most
:data:`tolalloc.whatif.SAMPLES` samples each) are added to the samples. The exact method
(FFT), the allocation and the profile optimiser do not sample and are not in it.

The Sobol indices and the rare-event yield, where the run asks for them (the Settings keys
``sobol`` and ``rare_yield``, or the run's options), evaluate the model in float64 through
the standard space (:class:`tolalloc.rare.StandardSpace` into
:func:`tolalloc.rare.model_function`), a path of its own speed: its rate is measured too, on
one core (they run on one): a block of :data:`STANDARD_SMALL` points timed twice, then one
of :data:`STANDARD_BLOCK` twice where that takes under :data:`PILOT_SECONDS`, the faster
taken. The Sobol indices cost :func:`tolalloc.sensitivity.evaluations` evaluations at that
rate plus their bootstrap: :func:`tolalloc.sensitivity.intervals` on a design of the run's
shape timed at the two sizes of :data:`BOOTSTRAP_PILOT` resamples and extended along the
line through them to :data:`tolalloc.sensitivity.RESAMPLES` + 1. The rare-event yield costs at least
:func:`tolalloc.rare.samples_anyway` evaluations (none for a linear stack's exact
convolution); what it spends beyond them depends on what it finds, and the deadline bounds
it: past ``max_seconds`` no further batch starts.

The limit is the Settings key ``max_seconds`` (default 300 s, ``--set max_seconds=N``): a run
estimated longer is refused before any heavy work (:func:`enforce`, raising
:class:`~tolalloc.errors.TimeLimitError`, exit status 2; ``tolalloc check`` says the
estimate), and a run whose Monte Carlo reaches it anyway is stopped between chunks with
:func:`overrun`'s message (:func:`tolalloc.pipeline.run` gives the Monte Carlo the deadline).

A run of several outputs (:func:`estimate_outputs`, :class:`OutputsEstimate`) is each
output's run estimated as the workbook of that output alone, then the joint Monte Carlo
(:func:`tolalloc.outputs.joint_yield`, its own pilot on its own loop), one after another: their
sum is held against the one ``max_seconds`` of the whole run
(:func:`tolalloc.pipeline.run_outputs` gives every output's run and the joint Monte Carlo
the same deadline).
"""
from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass

import numpy as np

from . import rare, sensitivity, whatif
from .errors import TimeLimitError
from .formatting import duration
from .montecarlo import CHUNK, default_workers, plan_simulation
from .outputs import JOINT_BLOCK, joint_yield
from .project import Project, Settings, build_stack, output_project, shared_outputs
from .stack import Stack, unknown_shift_rows

__all__ = ["PILOT_SECONDS", "Estimate", "OutputsEstimate", "monte_carlo_runs", "estimate",
           "estimate_outputs", "enforce", "overrun", "seconds"]

#: a model whose chunk would take longer than this is timed on one block alone [s]
PILOT_SECONDS = 0.25
#: the standard-space pilot's blocks (module docstring) [points]
STANDARD_SMALL, STANDARD_BLOCK = 512, 8192
#: the joint Monte Carlo's blocks (tolalloc.outputs.JOINT_BLOCK) a run must exceed for its
#: pilot to time one of them (below, a block of 1,024 samples alone: :func:`_joint_rate`)
JOINT_PILOT_RUNS = 8
#: bootstrap resamples of the Sobol indices' two timed pilots, and the design points of
#: the small Sobol run before them
BOOTSTRAP_PILOT, BOOTSTRAP_WARM_UP = (4, 24), 256


@dataclass(frozen=True)
class Estimate:
    """The estimated wall time of a run's Monte Carlo.

    seconds : the estimate; runs : Monte Carlo runs of ``samples`` samples each
    rate : samples per second on one core, measured by the pilot of ``pilot`` samples
    workers : the threads or processes the chunks run on; cores : the cores assumed free
        for them (at most ``workers``); load : the load average that decided it, or None
    """

    seconds: float
    runs: int
    samples: int
    rate: float
    pilot: int
    workers: int
    cores: float
    load: float | None = None
    #: the samples of the what-if's Monte Carlo points (tolalloc.whatif), in ``seconds`` too
    what_if_samples: int = 0
    #: the Sobol indices' model evaluations and their time with the bootstrap [s] (0: not
    #: asked for), in ``seconds`` too
    sobol_evaluations: int = 0
    sobol_seconds: float = 0.0
    #: the rare-event yield's least model evaluations and their time [s], in ``seconds`` too
    rare_evaluations: int = 0
    rare_seconds: float = 0.0
    #: model evaluations per second of the standard-space path on one core (module
    #: docstring); None where neither is asked for
    standard_rate: float | None = None

    @property
    def monte_carlo_seconds(self) -> float:
        return self.seconds - self.sobol_seconds - self.rare_seconds

    @property
    def analyses(self) -> str:
        """What the estimate counts besides the Monte Carlo, in the Settings' words:
        'the Sobol indices (sobol)', 'the rare-event yield (rare_yield)' or both; '' none."""
        named = [name for name, evaluations in (("the Sobol indices (sobol)",
                                                 self.sobol_evaluations),
                                                ("the rare-event yield (rare_yield)",
                                                 self.rare_evaluations)) if evaluations]
        return " and ".join(named)

    def describe(self) -> str:
        """``2 runs of 100,000 samples: about 0.011 s on 2 workers (...)``, then the Sobol
        indices' and the rare-event yield's parts where they are counted."""
        parts = []
        if self.runs or self.what_if_samples:
            runs = f"{self.runs} run{'s' if self.runs != 1 else ''}"
            free = (f" sharing {self.cores:.1f} free cores (load average {self.load:.1f})"
                    if self.cores < self.workers else "")
            what_if = (f" and the what-if's {self.what_if_samples:,} samples"
                       if self.what_if_samples else "")
            parts.append(f"{runs} of {self.samples:,} samples{what_if}: about "
                         f"{duration(self.monte_carlo_seconds)} on {self.workers} "
                         f"worker{'s' if self.workers != 1 else ''}{free} (a pilot of "
                         f"{self.pilot:,} samples ran at {self.rate:.3g} samples/s on one "
                         "core)")
        if self.sobol_evaluations:
            parts.append(f"the Sobol indices (sobol), {self.sobol_evaluations:,} model "
                         f"evaluations and the bootstrap: about {duration(self.sobol_seconds)}")
        if self.rare_evaluations:
            parts.append(f"the rare-event yield (rare_yield), at least "
                         f"{self.rare_evaluations:,} model evaluations: about "
                         f"{duration(self.rare_seconds)}")
        if self.standard_rate is not None:
            parts[-1] += (f" (their model ran at {self.standard_rate:.3g} evaluations/s on one "
                          "core)")
        return "; ".join(parts)


def monte_carlo_runs(settings: Settings, stack: Stack) -> int:
    """The Monte Carlo runs :func:`tolalloc.pipeline.run` makes (module docstring)."""
    runs = 0
    if settings.yield_method in ("monte-carlo", "both"):
        sides = 2 if unknown_shift_rows(stack) else 1
        runs = sides * (2 if settings.method != "none" else 1)
    if settings.is_rv and settings.stagger_fraction is not None:
        runs += 1
    return runs


def _timed(plan) -> float:
    start = time.perf_counter()
    plan.run(0, 1)
    return time.perf_counter() - start


def _rate(stack: Stack, settings: Settings) -> tuple[float, int]:
    """(samples per second on one core, samples timed): the pilot (module docstring)."""
    plan = plan_simulation(stack, settings.lower_limit, settings.upper_limit,
                           samples=2 * CHUNK, rng=0, stagger_angle=settings.stagger_angle,
                           max_preload=settings.max_preload)
    block = plan.chunk_sizes(0)[0]
    small = dataclasses.replace(plan, samples=block)
    first = min(_timed(small) for _ in range(2))  # the first also pays one-time costs
    if first * CHUNK / block > PILOT_SECONDS:
        return block / first, block
    return CHUNK / min(_timed(plan) for _ in range(3)), CHUNK


def _standard_rate(stack: Stack) -> float:
    """Model evaluations per second through the standard space on one core (module
    docstring)."""
    space, output = rare.StandardSpace(stack), rare.model_function(stack)
    rng = np.random.default_rng(0)

    def timed(size: int) -> float:
        u = rng.standard_normal((space.rows, size))
        start = time.perf_counter()
        output(space.values(u))
        return time.perf_counter() - start

    first = min(timed(STANDARD_SMALL) for _ in range(2))
    if first * STANDARD_BLOCK / STANDARD_SMALL > PILOT_SECONDS:
        return STANDARD_SMALL / first
    return STANDARD_BLOCK / min(timed(STANDARD_BLOCK) for _ in range(2))


def _bootstrap_seconds(stack: Stack) -> float:
    """The Sobol point estimate and bootstrap's time on the design of ``stack`` (module
    docstring): :func:`tolalloc.sensitivity.intervals` of a design of the run's shape timed
    at the two sizes of :data:`BOOTSTRAP_PILOT` resamples (the smaller twice, the faster
    taken), extended along the line through them to
    :data:`tolalloc.sensitivity.RESAMPLES` + 1 (scipy's bootstrap has a fixed cost of its
    own: 0.1 s against 3 ms a resample here, so one size alone errs)."""
    n = sensitivity.SAMPLES
    rng = np.random.default_rng(0)
    # first a small Sobol run of the stack itself, as the run's bootstrap comes after its
    # own design: a bootstrap in a process that has not made one took 3x longer here
    sensitivity.sobol(stack, rng, samples=BOOTSTRAP_WARM_UP, resamples=BOOTSTRAP_PILOT[0])
    rows = len(stack.contributors)
    f_a, f_b, f_ab = rng.random(n), rng.random(n), rng.random((rows, n))

    def timed(resamples: int) -> float:
        start = time.perf_counter()
        sensitivity.intervals(f_a, f_b, f_ab, rng, resamples)
        return time.perf_counter() - start

    few, more = BOOTSTRAP_PILOT
    first = min(timed(few) for _ in range(2))
    slope = max(timed(more) - first, 0.0) / (more - few)
    return first + slope * (sensitivity.RESAMPLES + 1 - few)


def estimate(settings: Settings, stack: Stack, *, samples: int | None = None,
             workers: int | None = None, sobol: bool | None = None,
             rare_yield: bool | None = None) -> Estimate | None:
    """The estimated time of the Monte Carlo of ``stack`` as ``settings`` ask for it, with
    the Sobol indices and the rare-event yield where they are asked for (None: none of
    them). samples : the run's (default the settings'); workers : the threads or processes
    of the run (default: the threads of :func:`tolalloc.montecarlo.default_workers` on the
    cores the load leaves free); sobol, rare_yield : the run's options (None: the Settings
    keys). Raises InputError where the Monte Carlo itself would (its arguments, a formula's
    domain)."""
    runs = monte_carlo_runs(settings, stack)
    samples = int(settings.samples if samples is None else samples)
    # the what-if's Monte Carlo points, of fewer samples each (tolalloc.whatif)
    extra = whatif.monte_carlo_points(stack, settings.lower_limit, settings.upper_limit,
                                      settings.method != "none") * min(samples, whatif.SAMPLES)
    sobol = settings.sobol if sobol is None else sobol
    rare_yield = settings.rare_yield if rare_yield is None else rare_yield
    sobol_evaluations = sensitivity.evaluations(len(stack.contributors)) if sobol else 0
    rare_evaluations = rare.samples_anyway(stack) if rare_yield else 0
    if not runs and not extra and not sobol_evaluations and not rare_evaluations:
        return None
    threads = workers is None
    workers = max(1, min(workers or default_workers(), -(-samples // CHUNK)))
    rate, pilot = _rate(stack, settings) if runs or extra else (0.0, 0)
    cores, load = float(workers), None
    if threads and workers > 1 and hasattr(os, "getloadavg"):
        load = os.getloadavg()[0]
        cores = min(float(workers), max(1.0, default_workers() - load + 1.0))
    seconds = (runs * samples + extra) / rate / cores if rate else 0.0
    standard = (_standard_rate(stack) if sobol_evaluations or rare_evaluations else None)
    sobol_seconds = (sobol_evaluations / standard + _bootstrap_seconds(stack)
                     if sobol_evaluations else 0.0)
    rare_seconds = rare_evaluations / standard if rare_evaluations else 0.0
    return Estimate(seconds + sobol_seconds + rare_seconds, runs, samples, rate, pilot,
                    workers, cores, load, extra, sobol_evaluations, sobol_seconds,
                    rare_evaluations, rare_seconds, standard)


def _summed(name: str) -> property:
    """The property ``name`` of :class:`OutputsEstimate`: the sum of its parts'."""
    return property(lambda self: sum(getattr(e, name) for e in self._parts()),
                    doc=f"The parts' {name}, summed.")


@dataclass(frozen=True)
class OutputsEstimate:
    """The estimated wall time of a run of several outputs (tolalloc.pipeline.run_outputs):
    each output's run, estimated as the workbook of that output alone would be
    (:func:`estimate`), and the joint Monte Carlo after them, one after another; the sum is
    held against ``max_seconds`` (:func:`enforce` takes it as it takes an :class:`Estimate`).

    outputs : (name, Estimate or None) per output, in the Outputs sheet's order
    joint : the joint Monte Carlo's estimate (one run of ``samples``, on one core), or None
    """

    outputs: tuple[tuple[str, Estimate | None], ...]
    joint: Estimate | None

    def _parts(self) -> list[Estimate]:
        return [e for _, e in self.outputs if e is not None] + (
            [self.joint] if self.joint is not None else [])

    seconds = _summed("seconds")
    monte_carlo_seconds = _summed("monte_carlo_seconds")
    runs = _summed("runs")
    what_if_samples = _summed("what_if_samples")
    sobol_evaluations = _summed("sobol_evaluations")
    sobol_seconds = _summed("sobol_seconds")
    rare_evaluations = _summed("rare_evaluations")
    rare_seconds = _summed("rare_seconds")

    @property
    def samples(self) -> int:
        """The samples of every run (one count for all outputs and the joint Monte Carlo)."""
        return max((e.samples for e in self._parts()), default=0)

    @property
    def analyses(self) -> str:
        return " and ".join(dict.fromkeys(e.analyses for e in self._parts() if e.analyses))

    def lines(self) -> list[str]:
        """The headline (``in all about 1.2 s for 2 outputs and their joint Monte Carlo, one
        after another``), then each output's and the joint Monte Carlo's own estimate."""
        parts = [f"{name}: {e.describe()}" if e is not None else f"{name}: no sampling"
                 for name, e in self.outputs]
        if self.joint is not None:
            parts.append(f"the joint Monte Carlo: {self.joint.describe()}")
        return [f"in all about {duration(self.seconds)} for {len(self.outputs)} outputs"
                f"{' and their joint Monte Carlo' if self.joint is not None else ''}, one "
                "after another"] + parts

    def describe(self) -> str:
        """:meth:`lines` on one line."""
        headline, *parts = self.lines()
        return f"{headline}: " + "; ".join(parts)


def _joint_rate(stack: Stack, outputs, samples: int, **stagger) -> tuple[float, int]:
    """(samples per second, samples timed) of the joint Monte Carlo (``stagger``: its
    stagger_angle and max_preload): a small block timed twice, its fixed costs making the
    estimate err long; for a run of more than JOINT_PILOT_RUNS of its own blocks, one such
    block timed once where that takes under PILOT_SECONDS (a pilot never costs more than the
    run it estimates)."""
    def timed(size: int) -> float:
        start = time.perf_counter()
        joint_yield(stack, outputs, samples=size, seed=0, **stagger)
        return time.perf_counter() - start

    small = 1024
    first = min(timed(small) for _ in range(2))
    if samples <= JOINT_PILOT_RUNS * JOINT_BLOCK or first * JOINT_BLOCK / small > PILOT_SECONDS:
        return small / first, small
    return JOINT_BLOCK / timed(JOINT_BLOCK), JOINT_BLOCK


def estimate_outputs(project: Project, *, samples: int | None = None,
                     workers: int | None = None, sobol: bool | None = None,
                     rare_yield: bool | None = None, shared=None) -> OutputsEstimate:
    """The estimated time of a run of several outputs (:class:`OutputsEstimate`): each
    output's :func:`estimate` on its own stack and settings, the run's options for all, and
    the joint Monte Carlo of ``samples`` over the shared rows, timed by its own pilot;
    ``shared`` the project's (stack, outputs) where the caller has them
    (tolalloc.project.shared_outputs). Raises InputError where the run itself would."""
    stack, outputs = shared if shared is not None else shared_outputs(project)
    parts = []
    for spec in project.outputs:
        alone = output_project(project, spec)
        parts.append((spec.name, estimate(alone.settings, build_stack(alone), samples=samples,
                                          workers=workers, sobol=sobol,
                                          rare_yield=rare_yield)))
    total = int(project.settings.samples if samples is None else samples)
    rate, pilot = _joint_rate(stack, outputs, total, **project.settings.joint_stagger)
    joint = Estimate(total / rate, 1, total, rate, pilot, 1, 1.0)
    return OutputsEstimate(tuple(parts), joint)


def seconds(value: float) -> str:
    """A limit in seconds as written: ``300``, ``1,000,000``, ``0.5``."""
    return f"{value:,.10g}"


def _limit(settings: Settings) -> str:
    cell = settings.cells.get("max_seconds")
    return f"max_seconds = {seconds(settings.max_seconds)} s" + (f" ({cell})" if cell else "")


def enforce(found: Estimate | OutputsEstimate | None, settings: Settings) -> None:
    """Raise TimeLimitError when the estimate is over ``max_seconds`` (module docstring)."""
    if found is None or found.seconds <= settings.max_seconds:
        return
    left = settings.max_seconds - found.sobol_seconds - found.rare_seconds
    monte_carlo = found.monte_carlo_seconds
    fit = found.samples * left / monte_carlo if monte_carlo > 0 and left > 0 else 0
    fit = int(float(f"{fit:.2g}")) if fit >= 1 else 0
    fewer = (f"ask for at most about {fit:,} samples" if fit >= 1
             else "ask for fewer samples (at this rate not one fits the limit)")
    fewer += " (the Settings key samples: --set samples=N, or run's --samples)"
    what = "the Monte Carlo"
    if found.analyses:
        what = (f"the Monte Carlo and {found.analyses}" if found.runs or found.what_if_samples
                else found.analyses)
        without = " and ".join(f"--set {key}=no" for key, evaluations in
                               (("sobol", found.sobol_evaluations),
                                ("rare_yield", found.rare_evaluations)) if evaluations)
        fewer = (f"run without {found.analyses} ({without})" if left <= 0 or not monte_carlo
                 else f"{fewer}, or run without {found.analyses} ({without})")
    raise TimeLimitError(
        f"{what} would take longer than {_limit(settings)}: {found.describe()}. "
        f"Either {fewer}, or raise the limit: --set max_seconds="
        f"{math.ceil(found.seconds * 1.2)} or the Settings key max_seconds.")


def overrun(settings: Settings, elapsed: float, found: Estimate | None,
            what: str = "the Monte Carlo") -> TimeLimitError:
    """The error of ``what`` (a Monte Carlo, the Sobol indices, the rare-event yield)
    stopped at ``max_seconds`` after ``elapsed`` seconds."""
    guess = f" (estimated {duration(found.seconds)} before it started)" if found else ""
    return TimeLimitError(
        f"{what} was stopped after {duration(elapsed)}: it reached "
        f"{_limit(settings)}{guess}; a busy machine or a model slower on some samples runs "
        "longer than its pilot. Raise the limit (--set max_seconds=N or the Settings key "
        "max_seconds) or ask for fewer samples.")
