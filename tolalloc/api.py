"""The Python API for notebooks and scripts; the command line is a thin layer over it.

>>> import tolalloc
>>> book = tolalloc.load("samples/RV-40E-121.xlsx")          # doctest: +SKIP
>>> result = book.run(samples=200_000, seed=1)               # doctest: +SKIP
>>> result.verdict.status, result.yield_                     # doctest: +SKIP
('fail', 0.69...)
>>> result.allocated_verdict.status, result.allocated_yield  # doctest: +SKIP
('pass', 0.998...)
>>> result.contributors.head()                               # doctest: +SKIP
>>> result.write("RV-40E-121.results.xlsx")                  # doctest: +SKIP

Tables are pandas DataFrames (pandas is imported when a table is first asked for):
``contributors`` (one row per contributor: band, sensitivity, moments, shares),
``allocation`` (old and new bands, cost, limit), ``histogram`` (the Monte Carlo histogram,
bin edges at the limits) and ``stages`` (per-stage nominal, mean, worst case; RV models).

Every command of the command line is one call here, and the command line only turns its
arguments into that call and its result into lines and an exit status:

=====================  ====================================================================
``tolalloc check``     :func:`check` -> :class:`CheckReport`
``tolalloc run``       :func:`load`, :meth:`Workbook.run` -> :class:`Result`, :meth:`Result.write`
``tolalloc watch``     :func:`load` and :meth:`Workbook.run` after every save (tolalloc.watch)
``tolalloc batch``     :func:`batch` -> :class:`BatchRun`
``tolalloc report``    :func:`report` -> :class:`tolalloc.htmlreport.ReportFiles`
``tolalloc new``       :func:`new` -> :class:`Template`
=====================  ====================================================================
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

# pipeline.run through its module: one stand-in (a test's) replaces it for every caller
from . import pipeline
from .budget import Estimate, OutputsEstimate, enforce, estimate, estimate_outputs
from .htmlreport import ReportFiles, check_available, check_report_paths, write_report
from .iotools import ReadLimits
from .iotools.measurements import has_measurements_sheet
from .measured import DEFAULT_CPK_TARGET, attach_measured
from .parallel import open_executor
from .project import Project, build_stack, shared_outputs
from .reader import ReadOptions, read_workbook
from .report import (outputs_summary, outputs_to_dict, summary as run_summary,
                     to_dict as run_document)
from .results import RunResult
from .rv import RVGeometry
from .suppliers import read_measured_rows
from .verdict import judge, judge_allocated

if TYPE_CHECKING:  # imported where used: it loads openpyxl, which `tolalloc check` does not
    from .batch import BatchResult


@dataclass(frozen=True)
class Workbook:
    """A workbook read into typed inputs; :meth:`run` evaluates it.

    project : the typed settings and contributors; warnings and notes say what the reader
        assumed (the same lines ``tolalloc check`` prints)
    measured : the capability of the rows its Measurements sheet measures
        (tolalloc.measured.MeasuredRow; empty without one), measured_warnings what reading
        them said
    """

    path: Path
    project: Project
    measured: tuple = ()
    measured_warnings: tuple[str, ...] = ()

    @property
    def warnings(self) -> tuple[str, ...]:
        return self.project.warnings + tuple(
            w for w in self.measured_warnings if w not in self.project.warnings)

    @property
    def notes(self) -> tuple[str, ...]:
        return self.project.notes

    def run_outputs(self, *, samples: int | None = None, seed: int | None = None, workers=None,
                    executor=None, rare_yield: bool | None = None,
                    sobol: bool | None = None):
        """Evaluate a workbook with an Outputs sheet (``tolalloc run`` on it): the joint
        allocation where the Settings ask, each output's own run and the joint yield
        (tolalloc.pipeline.run_outputs). ``rare_yield`` and ``sobol`` as :meth:`run` takes
        them, for every output (None: the Settings keys). Returns an :class:`OutputsResult`."""
        return OutputsResult(pipeline.run_outputs(self.project, pipeline.RunOptions(
            samples=samples, seed=seed, workers=workers, executor=executor,
            rare_yield=rare_yield, sobol=sobol)))

    def run(self, *, samples: int | None = None, seed: int | None = None, progress=None,
            workers: int | None = None, executor=None, cpk_target: float | None = None,
            replicates: int | None = None, rare_yield: bool | None = None,
            sobol: bool | None = None) -> "Result":
        """Evaluate, allocate and simulate as the Settings ask (``tolalloc run``).

        Parameters
        ----------
        samples, seed : int, optional
            Override the sheet's Monte Carlo size and seed (``--samples``, ``--seed``).
        progress : callable, optional
            ``progress(done, total)`` as the Monte Carlo's samples are drawn.
        workers : int, optional
            Threads (or, with ``executor``, the executor's workers) of the Monte Carlo.
        executor : concurrent.futures.Executor, optional
            Where the Monte Carlo's chunks run (a process pool, a Dask client's executor):
            the numbers are the same wherever they run.
        cpk_target : float, optional
            With measured rows: flag those whose Cpk 95 % lower bound is below it [1]
            (``batch --cpk-target``; default 1.33).
        replicates : int, optional
            With measured rows: bootstrap replicates of the as-measured yield's interval
            (``batch --bootstrap``).
        rare_yield : bool, optional
            Also estimate each side's failure rate at ppm with its interval (tolalloc.rare;
            ``run --rare``); default the Settings key ``rare_yield``.
        sobol : bool, optional
            Also compute each contributor's Sobol first-order and total indices with 95 %
            intervals (tolalloc.sensitivity; ``run --sobol``); default the Settings key
            ``sobol``.

        Returns
        -------
        Result
            The run's results; with measured rows, their capability and the as-measured
            yield as ``tolalloc batch`` reports them (tolalloc.measured.attach_measured).
        """
        result = pipeline.run(self.project, pipeline.RunOptions(
            samples=samples, seed=seed, progress=progress, workers=workers, executor=executor,
            rare_yield=rare_yield, sobol=sobol))
        result = attach_measured(
            result, self.measured, self.measured_warnings,
            cpk_target=DEFAULT_CPK_TARGET if cpk_target is None else cpk_target,
            replicates=replicates, workers=workers, executor=executor)
        return Result(result)


def _read_options(model, lower, upper, columns, limits, settings):
    """The reading options of :func:`load` and :func:`check` as the reader takes them."""
    return ReadOptions(model=model, lower_limit=lower, upper_limit=upper,
                       columns=Path(columns) if columns is not None else None,
                       limits=limits or ReadLimits(),
                       settings=tuple((str(k), str(v)) for k, v in settings))


def load(path: str | os.PathLike, *, model: str | None = None, lower: float | None = None,
         upper: float | None = None, columns: str | os.PathLike | None = None,
         limits=None, settings=()) -> Workbook:
    """Read a workbook (or a supplier's sheet, .xls, .ods, .csv) and its Measurements sheet
    if it has one (tolalloc.measured).

    Parameters
    ----------
    path : str or os.PathLike
        The workbook.
    model : str, optional
        The model, for a sheet without Settings or to override them (``--model``).
    lower, upper : float, optional
        The output window [the output unit] (``--lower``, ``--upper``).
    columns : str or os.PathLike, optional
        A header mapping file (``--columns``).
    limits : tolalloc.iotools.ReadLimits, optional
        The package bounds (``--max-part-mb``).
    settings : sequence of (str, str)
        (key, value text) pairs, any Settings key read as in the Settings sheet
        (``--set KEY=VALUE``).

    Returns
    -------
    Workbook
        The typed inputs, the measured rows and what the reader said.

    Raises
    ------
    tolalloc.errors.WorkbookError
        Listing every problem of the workbook (InputError for the measurements).
    """
    path = Path(path)
    project = read_workbook(path, _read_options(model, lower, upper, columns, limits, settings))
    rows, said = [], []
    if has_measurements_sheet(path, limits):
        rows, said = read_measured_rows(project, [(path, None, path.name)], limits=limits)
    return Workbook(path, project, tuple(rows), tuple(said))


@dataclass(frozen=True)
class CheckReport:
    """What :func:`check` read from one workbook (what ``tolalloc check`` prints).

    Attributes
    ----------
    path : Path
        The workbook as named.
    model : str
        'rv', 'linear' or 'formula' (the Settings' ``model``).
    contributors : int
        Rows of the stack.
    unit : str
        The output's unit (arcmin for the RV model).
    lower_limit, upper_limit : float
        The output window [``unit``].
    method, yield_method : str
        The allocation criterion and how the yield is computed (the Settings).
    geometry : tolalloc.rv.RVGeometry or None
        The RV model's geometry, derived and checked (lengths [mm]); None for the others.
    stage_rows : tuple of (str, int)
        Per stage of the RV model ('stage1', ...), the rows it holds; empty for the others.
    notes, warnings : tuple of str
        What the reader assumed and what it warns about (the lines ``check`` prints).
    estimate : tolalloc.budget.Estimate or tolalloc.budget.OutputsEstimate or None
        The Monte Carlo's time estimate (a pilot of one chunk at most; None when the run
        samples nothing); for several outputs, each output's (a pilot each) and the joint
        Monte Carlo's (its own pilot), their sum held against the limit; :func:`check`
        refuses a run it puts over ``max_seconds``.
    max_seconds : float
        The time limit the estimate was held against [s].
    outputs : tuple of (str, float, float, str)
        An Outputs sheet's outputs: name, lower and upper limit [unit] (+-inf for an open
        side) and unit; empty for one output (the window above).
    """

    path: Path
    model: str
    contributors: int
    unit: str
    lower_limit: float
    upper_limit: float
    method: str
    yield_method: str
    geometry: RVGeometry | None = None
    stage_rows: tuple[tuple[str, int], ...] = ()
    notes: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    estimate: Estimate | OutputsEstimate | None = None
    max_seconds: float = math.inf
    outputs: tuple[tuple[str, float, float, str], ...] = ()


def check(path: str | os.PathLike, *, model: str | None = None, lower: float | None = None,
          upper: float | None = None, columns: str | os.PathLike | None = None,
          limits=None, settings=()) -> CheckReport:
    """Read and validate a workbook without running it (``tolalloc check``).

    Parameters
    ----------
    path : str or os.PathLike
        The workbook (.xlsx, .xlsm, .xls, .ods, .csv).
    model, lower, upper, columns, limits, settings
        The reading options, as :func:`load` takes them (``lower``, ``upper`` [the output
        unit]).

    Returns
    -------
    CheckReport
        The model, the stack's size and unit, the window, the RV geometry and what the
        reader said.

    Raises
    ------
    tolalloc.errors.WorkbookError
        Listing every problem of the workbook (or GeometryError for an RV geometry that does
        not hold together).
    tolalloc.errors.TimeLimitError
        When the Monte Carlo the workbook asks for is estimated over ``max_seconds``.
    """
    path = Path(path)
    project = read_workbook(path, _read_options(model, lower, upper, columns, limits, settings))
    settings_ = project.settings
    if project.outputs:
        # several outputs: their shared stack (a formula model's is that of its first
        # output's formula, every output's linearised at the nominal on the way); the time
        # of every output's run and of the joint Monte Carlo, as run_outputs holds it
        stack = shared_outputs(project)[0]
        found = estimate_outputs(project)
    else:
        stack = build_stack(project)
        found = estimate(settings_, stack)  # a pilot of one chunk at most (tolalloc.budget)
    enforce(found, settings_)
    geometry, stage_rows = None, ()
    if settings_.is_rv:
        geometry = project.geometry()
        stage_rows = tuple((stage, stack.row_stages.count(stage)) for stage in stack.stages)
    return CheckReport(path, settings_.model, len(stack.contributors), stack.unit,
                       settings_.lower_limit, settings_.upper_limit, settings_.method,
                       settings_.yield_method, geometry, stage_rows, tuple(project.notes),
                       tuple(project.warnings), found, settings_.max_seconds,
                       tuple((o.name, o.lower_limit, o.upper_limit, o.unit)
                             for o in project.outputs))


def _yield_of(mc, exact) -> float | None:
    if mc is not None:
        return (mc.stagger or mc).yield_
    return exact.yield_ if exact is not None else None


@dataclass
class Result:
    """One run's results: the typed :class:`~tolalloc.results.RunResult` and its tables."""

    run: RunResult
    _document: dict | None = field(default=None, repr=False)

    # -- the document and the headline -------------------------------------------------------
    def to_dict(self) -> dict:
        """The JSON document (what ``tolalloc run --json`` prints)."""
        if self._document is None:
            self._document = run_document(self.run)
        return self._document

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    @property
    def verdict(self):
        """The verdict of the design as submitted (the workbook's bands; tolalloc.verdict)."""
        return judge(self.run)

    @property
    def allocated_verdict(self):
        """The verdict of the allocated bands; None when no allocation was asked for."""
        return judge_allocated(self.run)

    @property
    def yield_(self) -> float | None:
        """The yield of the design as submitted: the Monte Carlo one (the staggered one with
        a stagger), else the exact one."""
        return _yield_of(self.run.submitted_monte_carlo, self.run.submitted_exact)

    @property
    def allocated_yield(self) -> float | None:
        """The yield of the allocated bands; None without a successful allocation."""
        if self.run.bands != "allocated":
            return None
        return _yield_of(self.run.monte_carlo, self.run.exact)

    def summary(self) -> str:
        return run_summary(self.run)

    # -- tables --------------------------------------------------------------------------
    @property
    def contributors(self):
        import pandas as pd

        return pd.DataFrame(self.to_dict()["contributors"]).set_index("id")

    @property
    def allocation(self):
        import pandas as pd

        rows = self.to_dict().get("allocation", {}).get("rows", [])
        return pd.DataFrame(rows).set_index("id") if rows else pd.DataFrame()

    @property
    def histogram(self):
        """Monte Carlo histogram: one row per bin (low, high, count, inside the window)."""
        import pandas as pd

        mc = self.to_dict().get("monte_carlo")
        if not mc:
            return pd.DataFrame(columns=["low", "high", "count", "inside"])
        edges, counts = mc["histogram"]["edges"], mc["histogram"]["counts"]
        lower, upper = self.run.project.settings.lower_limit, self.run.project.settings.upper_limit
        return pd.DataFrame({"low": edges[:-1], "high": edges[1:], "count": counts,
                             "inside": [lower <= a and b <= upper
                                        for a, b in zip(edges[:-1], edges[1:])]})

    @property
    def stages(self):
        """Per stage (and the total): nominal, mean, worst-case min and max (of the workbook
        bands), Monte Carlo mean and standard deviation where simulated (of the bands
        ``monte_carlo.bands``, the allocated ones where allocation succeeded)."""
        import pandas as pd

        document = self.to_dict()
        worst = document["worst_case"].get("stages") or {
            "total": {"min": document["worst_case"]["min"], "max": document["worst_case"]["max"]}}
        mc = document.get("monte_carlo") or {}
        simulated = dict(mc.get("stages") or {})
        if mc:  # the total is the simulated output itself, not a stage summary
            simulated["total"] = {"mean": mc.get("mean"), "std": mc.get("std")}
        rows = []
        for stage in document["nominal"]:
            row = {"stage": stage, "nominal": document["nominal"][stage],
                   "mean": document["mean"][stage], "worst_case_min": worst[stage]["min"],
                   "worst_case_max": worst[stage]["max"]}
            if stage in simulated:
                row.update(simulated_mean=simulated[stage].get("mean"),
                           simulated_std=simulated[stage].get("std"))
            rows.append(row)
        return pd.DataFrame(rows).set_index("stage")

    # -- outputs -------------------------------------------------------------------------
    def write(self, path: str | os.PathLike | None = None, *, in_place: bool = False,
              overwrite: bool = False):
        """Write the annotated results workbook (default ``IN.results.xlsx``); the
        :class:`~tolalloc.writer.WriteReport` says where and what could not be kept."""
        from .writer import write_results

        written = write_results(self.run, Path(path) if path is not None else None,
                                in_place=in_place, overwrite=overwrite, document=self.to_dict())
        self.to_dict()["output"] = str(written.path)
        return written

    def report(self, html: str | os.PathLike | None = None, pdf: str | os.PathLike | None = None,
               *, overwrite: bool = False):
        """Write the HTML (and PDF) report of this run (needs the ``report`` extra)."""
        return write_report(self.to_dict(), Path(html) if html else None,
                            Path(pdf) if pdf else None, overwrite=overwrite)


# -- the other commands ----------------------------------------------------------------------
def check_report(html: str | os.PathLike | None, pdf: str | os.PathLike | None, source=None, *,
                 overwrite: bool = False) -> None:
    """Fail before a run when the report asked for could not be written.

    Parameters
    ----------
    html, pdf : str or os.PathLike or None
        The report paths asked for (nothing is checked when both are None).
    source : optional
        What the report will be of (the input workbook, a batch output): a report path may
        not be it.
    overwrite : bool
        Replace a file that tolalloc did not write (``--force``).

    Raises
    ------
    tolalloc.errors.OutputError
        For a path that may not be written, or a package the report needs that is missing
        (WeasyPrint for a PDF; the ``report`` extra).
    """
    if html is None and pdf is None:
        return

    check_available(pdf=pdf is not None)
    check_report_paths(html, pdf, source, overwrite)


def report(source, html: str | os.PathLike | None = None, pdf: str | os.PathLike | None = None,
           *, paper: str = "A4", overwrite: bool = False, limits=None) -> ReportFiles:
    """Write the HTML and/or PDF report of a run or a batch (``tolalloc report``).

    Parameters
    ----------
    source : dict, tolalloc.batch.BatchResult, str or os.PathLike
        A run document (:meth:`Result.to_dict`), a batch result, or the path of a results
        workbook, a run or batch JSON document, a batch summary workbook or output folder.
    html, pdf : str or os.PathLike or None
        Where to write the report; at least one.
    paper : {'A4', 'Letter'}
        The page size of the PDF and of printing.
    overwrite : bool
        Replace a file that tolalloc did not write (``--force``).
    limits : tolalloc.iotools.ReadLimits, optional
        The limits a results workbook is read within (default :class:`ReadLimits()`;
        ``--max-part-mb`` raises them).

    Returns
    -------
    tolalloc.htmlreport.ReportFiles
        The paths written, the PDF's pages and the notes on what the source could not give.

    Raises
    ------
    tolalloc.errors.InputError
        When the source cannot be read.
    tolalloc.errors.OutputError
        When neither path is given, a path may not be written, or a package is missing.
    """
    return write_report(source, Path(html) if html is not None else None,
                        Path(pdf) if pdf is not None else None, paper=paper,
                        overwrite=overwrite, limits=limits)


@dataclass(frozen=True)
class BatchRun:
    """What :func:`batch` ran and wrote (what ``tolalloc batch`` reports).

    Attributes
    ----------
    result : tolalloc.batch.BatchResult
        Every input's entry, the skipped files, the exit status (:attr:`exit_code`).
    output : Path
        The output folder, or the summary workbook when only that was asked for.
    written : tuple of Path
        The summary files written (summary.xlsx, .csv, .json; or the one workbook).
    reported : tuple of Path
        The HTML / PDF report files written.
    where : str
        Where the inputs ran ('this process', '2 processes', 'Dask at ...').
    """

    result: BatchResult
    output: Path
    written: tuple[Path, ...]
    reported: tuple[Path, ...]
    where: str

    @property
    def exit_code(self) -> int:
        """0 when every input is ok, 2 if any could not be read, run or written, else 3 if an
        allocation was infeasible or failed (:attr:`tolalloc.batch.BatchResult.exit_code`)."""
        return self.result.exit_code

    @property
    def documents_written(self) -> int:
        """Inputs whose results workbook and JSON document went into the output folder."""
        return sum(1 for e in self.result.entries if e.data.get("json"))

    def to_dict(self) -> dict:
        """The ``tolalloc batch --json`` document, with where it was written."""
        document = self.result.to_dict()
        document["output"] = str(self.written[0] if self.output.suffix.lower() == ".xlsx"
                                 else self.output)
        document["summary_files"] = [str(p) for p in self.written]
        return document

    def summary(self) -> str:
        """The printed summary of the batch, worst yield first."""
        from .batch import summary

        return summary(self.result)


def batch(files, output: str | os.PathLike, *, base: str | os.PathLike | None = None,
          combine=(), measured=(), samples: int | None = None, seed: int | None = None,
          jobs: int | None = None, scheduler: str | None = None, cpk_target: float | None = None,
          replicates: int | None = None, overwrite: bool = False,
          report_html: str | os.PathLike | None = None,
          report_pdf: str | os.PathLike | None = None, progress=None,
          timeout: float | None = None, limits=None) -> BatchRun:
    """Run many workbooks, or supplier sheets on a base design, into one summary
    (``tolalloc batch``; the module docstring of :mod:`tolalloc.batch` says what is read,
    skipped and written).

    Parameters
    ----------
    files : sequence of str or os.PathLike
        Workbooks or supplier sheets: files, folders, glob patterns.
    output : str or os.PathLike
        The output folder (created if missing: per input a results workbook and JSON
        document, and summary.xlsx / .csv / .json), or a path ending in .xlsx: only the
        summary workbook, there.
    base : str or os.PathLike, optional
        The base design; each file then holds only the rows its supplier makes.
    combine : sequence of str
        'A.xlsx+B.xlsx' supplier sheets evaluated together as one build (needs ``base``).
    measured : sequence of str
        'SUPPLIER=FILE[,FILE]' measurement files of the parts SUPPLIER made.
    samples : int, optional
        Monte Carlo samples of every input (overrides the sheets).
    seed : int, optional
        The batch seed: each input's seed derives from it and the input's SHA-256.
    jobs : int, optional
        Inputs run at once in a process pool (default: the cores available).
    scheduler : str, optional
        'local' (a local Dask cluster of ``jobs`` workers) or a Dask scheduler address.
    cpk_target : float, optional
        Measured rows whose Cpk 95 % lower bound is below it are flagged [1]; default
        :data:`tolalloc.measured.DEFAULT_CPK_TARGET` (1.33).
    replicates : int, optional
        Bootstrap replicates of the as-measured yield's interval (default: as many as make
        its ends stable; 0: the binomial interval only).
    overwrite : bool
        Replace output files that tolalloc did not write (``--force``).
    report_html, report_pdf : str or os.PathLike, optional
        Also write the HTML / PDF supplier report of the batch (checked before the run).
    progress : callable, optional
        ``progress(done, total, entry)`` after each input.
    timeout : float, optional
        Wall-clock limit of each input [s] (None: none); an input past it is that input's
        failure ("timed out") and the others finish.
    limits : tolalloc.iotools.ReadLimits, optional
        The limits every input (and the base design) is read within (default
        :class:`ReadLimits()`; ``--max-part-mb`` raises them).

    Returns
    -------
    BatchRun
        The batch's result, the summary and report files written, where it ran.

    Raises
    ------
    tolalloc.errors.InputError
        For no input, a bad pattern or combination, a base design that cannot be read, a bad
        ``jobs`` or an unreachable scheduler (each input's own problems are its entry's).
    tolalloc.errors.OutputError
        For an output (or report) path that may not be written; nothing has run then.
    """
    from .batch import (check_output_folder, check_summary_path, run_batch,
                        write_batch_summary, write_summary_files)

    output = Path(output)
    legacy = output.suffix.lower() == ".xlsx"
    if legacy:  # fail before running
        check_summary_path(output, [Path(p) for p in files if Path(p).is_file()],
                           overwrite=overwrite)
    else:  # the folder first: a report may be asked for inside it
        check_output_folder(output, overwrite=overwrite)
    check_report(report_html, report_pdf, None, overwrite=overwrite)
    with open_executor(jobs, scheduler) as parallel:
        result = run_batch(
            [str(p) for p in files], pipeline.RunOptions(samples=samples, seed=seed), base=base,
            combine=combine, measured=measured, output=output,
            executor=parallel if parallel.executor is not None else None,
            cpk_target=DEFAULT_CPK_TARGET if cpk_target is None else cpk_target,
            replicates=replicates, overwrite=overwrite,
            keep_documents=legacy and bool(report_html or report_pdf), progress=progress,
            timeout=timeout,
            read_options=ReadOptions(limits=limits) if limits is not None else None)
        where = parallel.where
    if legacy:
        written = [write_batch_summary(result, output, overwrite=overwrite)]
    else:
        written = write_summary_files(result, output)
    reported = ()
    if report_html is not None or report_pdf is not None:
        files_ = report(result if legacy else output, report_html, report_pdf,
                        overwrite=overwrite)
        reported = tuple(p for p in (files_.html, files_.pdf) if p is not None)
    return BatchRun(result, output, tuple(written), reported, where)


@dataclass(frozen=True)
class Template:
    """What :func:`new` wrote: the template's ``path`` and its ``model``."""

    path: Path
    model: str


def new(model: str, path: str | os.PathLike, *, overwrite: bool = False) -> Template:
    """Write a blank template (``tolalloc new``).

    Parameters
    ----------
    model : str
        One of :data:`tolalloc.schema.MODELS` ('rv', 'linear', 'formula'); 'linear-stack' is
        'linear'.
    path : str or os.PathLike
        Where to write it (.xlsx; written atomically).
    overwrite : bool
        Replace an existing file (``--force``).

    Returns
    -------
    Template
        The path written and the model's name.

    Raises
    ------
    tolalloc.errors.OutputError
        For a name not ending in .xlsx or a file that exists (without ``overwrite``).
    """
    from .template import write_template

    model = "linear" if model == "linear-stack" else model
    return Template(write_template(model, path, overwrite=overwrite), model)


@dataclass
class OutputsResult:
    """What a run of a workbook with an Outputs sheet computed (``run``: the
    tolalloc.results.OutputsRunResult): the roll-up and joint yield as text or JSON."""

    run: object
    _document: dict | None = field(default=None, repr=False)

    def summary(self) -> str:
        return outputs_summary(self.run)

    def to_dict(self) -> dict:
        """The JSON document (what ``tolalloc run --json`` prints)."""
        if self._document is None:
            self._document = outputs_to_dict(self.run)
        return self._document

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def write(self, path: str | os.PathLike | None = None, *, in_place: bool = False,
              overwrite: bool = False):
        """Write the results workbook (default ``IN.results.xlsx``): the roll-up, the joint
        yield and the joint allocation's bands (tolalloc.writer.write_outputs_results)."""
        from .writer import write_outputs_results

        written = write_outputs_results(self.run, Path(path) if path is not None else None,
                                        in_place=in_place, overwrite=overwrite,
                                        document=self.to_dict())
        self.to_dict()["output"] = str(written.path)
        return written

    def report(self, html: str | os.PathLike | None = None, pdf: str | os.PathLike | None = None,
               *, overwrite: bool = False):
        """Write the HTML (and PDF) report: the roll-up worst first, the joint yield, the
        joint allocation, then each output's own sections."""
        return write_report(self.to_dict(), Path(html) if html else None,
                            Path(pdf) if pdf else None, overwrite=overwrite)

    @property
    def errors(self) -> tuple[str, ...]:
        """Every output's design errors."""
        return tuple(text for _, single in self.run.outputs for text in single.errors)

    @property
    def exit_code(self) -> int:
        return self.run.exit_code
