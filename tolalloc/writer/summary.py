"""The Summary sheet: the verdict in words on its colour (row 1), then one table of every
number of the run by section (verdict, run, limits, the workbook bands' stack, yield,
allocation, stagger, profile, notes), each note naming the bands it describes; without an
allocation, the current bands' live table beside it (:mod:`tolalloc.writer.live`)."""
from __future__ import annotations

import math
from datetime import datetime
from pathlib import Path

from openpyxl.styles import Alignment, Font, PatternFill
from openpyxl.worksheet.worksheet import Worksheet

from ..formatting import percent_format
from ..results import RunResult
from ..schema import YIELD_METHOD_WORDS
from ..sheets import (DATE_FORMAT, FACTOR_FORMAT, HEADER_ROW, OUTPUT_FORMAT, SECTION_FONT, Book,
                      Column, heading, wrapped)
from .common import (ALLOCATED, TOP_CONTRIBUTORS, WORKBOOK, allocation_ran, allocation_succeeded,
                     fmt, page_beside, simulated_bands, yield_statement)
from .live import band_table_and_results

#: the verdict's colours (Excel's Good, Neutral and Bad cell styles)
VERDICT_FILLS = {"pass": PatternFill("solid", start_color="C6EFCE"),
                 "at-risk": PatternFill("solid", start_color="FFEB9C"),
                 "fail": PatternFill("solid", start_color="FFC7CE")}
VERDICT_TITLE_FONTS = {"pass": Font(bold=True, size=14, color="006100"),
                       "at-risk": Font(bold=True, size=14, color="9C5700"),
                       "fail": Font(bold=True, size=14, color="9C0006")}
VERDICT_FONTS = {status: Font(bold=True, color=font.color) for status, font
                 in VERDICT_TITLE_FONTS.items()}
TOP = Alignment(vertical="top")
TOP_LEFT = Alignment(horizontal="left", vertical="top")
TOP_WRAPPED = Alignment(vertical="top", wrap_text=True)


def _verdict_rows(add, section: str, prefix: str, verdict: dict) -> None:
    """One verdict's rows on the Summary, each quantity after ``prefix`` ('Allocated '; read
    back by tolalloc.htmlreport.readback)."""
    def name(text: str) -> str:  # 'Decided by', or 'Allocated decided by'
        return f"{prefix}{text[0].lower()}{text[1:]}" if prefix else text

    bands = {WORKBOOK: "workbook bands as submitted"}.get(verdict["bands"],
                                                          f"{verdict['bands']} bands")
    add(section, name("Verdict"), verdict["status"], "", verdict["reason"])
    add(section, name("Decided by"), verdict["basis"], "", f"of the {bands}; tolalloc.verdict")
    value = verdict.get("yield")
    if value is not None:
        method = verdict.get("yield_method")
        add(section, name("Yield"), value, "",
            f"{bands}, {YIELD_METHOD_WORDS.get(method, method)}: "
            + yield_statement(value, verdict.get("yield_ci95"), 0 if value == 1.0 else None,
                              None), percent_format(value))
    if not prefix:
        add(section, "Yield target", verdict["yield_target"], "", "Settings yield_target",
            percent_format(verdict["yield_target"]))
    low, high = verdict.get("yield_ci95") or (None, None)
    if low is not None and high is not None:  # the interval of the yield the verdict judged
        add(section, name("Verdict yield 95 % low"), low, "", bands, percent_format(low))
        add(section, name("Verdict yield 95 % high"), high, "", bands,
            percent_format(high))
    for action in verdict.get("actions") or ():
        add(section, name("Next step"), action)
    for note in verdict.get("notes") or ():
        add(section, name("Verdict note"), note)


def _monte_carlo_rows(add, section: str, prefix: str, monte_carlo: dict, unit: str,
                      bands: str) -> None:
    """A Monte Carlo part's rows on the Summary, each quantity after ``prefix`` ('Submitted
    '); ``bands`` starts every note."""
    def of(text: str = "") -> str:
        return bands + (f": {text}" if text else "")

    def name(text: str) -> str:  # 'Samples', or 'Submitted samples'; Monte Carlo kept
        if not prefix or text.startswith("Monte Carlo"):
            return prefix + text
        return f"{prefix}{text[0].lower()}{text[1:]}"

    interval = monte_carlo.get("yield_ci95") or [None, None]
    add(section, name("Monte Carlo yield"), monte_carlo["yield"], "",
        of(yield_statement(monte_carlo["yield"], interval, monte_carlo.get("failures"),
                           monte_carlo["samples"])), percent_format(monte_carlo["yield"]))
    add(section, name("Yield 95 % interval low"), interval[0], "",
        of(monte_carlo.get("interval", "")), percent_format(interval[0]))
    add(section, name("Yield 95 % interval high"), interval[1], "", of(),
        percent_format(interval[1]))
    add(section, name("Samples"), monte_carlo["samples"], "", of(), "#,##0")
    add(section, name("Below the lower limit"), monte_carlo.get("below_lower"), "",
        of("share"), percent_format(monte_carlo.get("below_lower")))
    add(section, name("Above the upper limit"), monte_carlo.get("above_upper"), "",
        of("share"), percent_format(monte_carlo.get("above_upper")))
    add(section, name("Monte Carlo mean"), monte_carlo.get("mean"), unit, of(), OUTPUT_FORMAT)
    add(section, name("Monte Carlo std"), monte_carlo.get("std"), unit, of(), OUTPUT_FORMAT)


def summary_sheet(book: Book, ws: Worksheet, result: RunResult, document: dict, source: Path,
                  moment: datetime, notes: list[str], provenance: str, *, live: bool) -> None:
    """The Summary: its table of every number (:func:`_summary_rows`), the verdict in words
    above it and, with ``live`` (no allocation), the current bands' live table beside it."""
    rows = _summary_rows(result, document, source, moment, notes)
    columns = [Column("Section", 14), Column("Quantity", 30), Column("Value", 20),
               Column("Unit", 8), Column("Note", 60)]
    book.table(ws, "summary", HEADER_ROW, 1, columns, [r[:5] for r in rows])
    for index, row in enumerate(rows, start=HEADER_ROW + 1):
        for column in (1, 2, 4):
            book.style(ws.cell(row=index, column=column), alignment=TOP)
        book.style(ws.cell(row=index, column=5), alignment=TOP_WRAPPED)
        book.style(ws.cell(row=index, column=3), number_format=row[5], alignment=TOP_LEFT)
        if isinstance(row[2], str) and len(row[2]) > 18 and not row[3] and not row[4]:
            wrapped(ws, index, 3, 3, row[2])  # long text over Value, Unit and Note
        elif isinstance(row[4], str) and len(row[4]) > 66:
            ws.row_dimensions[index].height = 13.5 * math.ceil(len(row[4]) / 66)
    if live:
        # to the right of the summary table (columns G on), so each table reads cleanly
        _summary_live(book, ws, result, len(columns) + 2)
    _summary_heading(book, ws, rows, document, simulated_bands(result, document), source,
                     provenance)
    if live:
        page_beside(ws, len(columns))


def _of(bands: str, text: str = "") -> str:
    """A stack quantity's note: it names its bands first."""
    return f"{bands} bands" + (f": {text}" if text else "")


def _achieved(document: dict) -> dict | None:
    """The allocated bands' stack (allocation["achieved"]) where the allocation succeeded."""
    allocation = document.get("allocation")
    return (allocation or {}).get("achieved") if allocation_succeeded(document) else None


def _summary_rows(result: RunResult, document: dict, source: Path, moment: datetime,
                  notes: list[str]) -> list[list]:
    """The Summary table by section, each row [section, quantity, value, unit, note, number
    format]: the verdicts, the run, the workbook bands' stack, the yields, the allocation,
    the stagger, the profile, the top contributors and the notes."""
    unit = document["unit"]
    rows: list[list] = []

    def add(section, quantity, value, row_unit="", note="", number_format=None):
        rows.append([section, quantity, value, row_unit, note, number_format])

    simulated = simulated_bands(result, document)
    monte_carlo = document.get("monte_carlo") or {}
    seed = monte_carlo.get("seed", document.get("seed", result.project.settings.seed))
    verdict = document.get("verdict")
    allocated_verdict = document.get("allocated_verdict")
    if verdict:  # the design as submitted first, then what the allocation would change
        _verdict_rows(add, "Verdict", "", verdict)
    if allocated_verdict:
        _verdict_rows(add, "Allocated verdict", "Allocated ", allocated_verdict)
    add("Run", "Input file", source.name)
    add("Run", "Written", moment, "", "local time", DATE_FORMAT)
    add("Run", "Tool version", f"{document['tool']['name']} {document['tool']['version']}")
    add("Run", "Document version", document["document_version"],
        note="the layout of this Summary and of the JSON document (tolalloc.document)")
    add("Run", "Model", document["model"])
    add("Run", "Contributors", len(document["contributors"]))
    add("Run", "Seed", seed if seed is not None else "none",
        note="Monte Carlo seed" if seed is not None else "no random sampling in this run")
    _workbook_stack_rows(add, document, unit)
    submitted = document.get("submitted_monte_carlo")
    if submitted:  # the workbook bands' own yield, beside their statistics
        _monte_carlo_rows(add, "Yield as submitted", "Submitted ", submitted, unit,
                          f"{WORKBOOK} bands as submitted")
    submitted_exact = document.get("submitted_exact")
    if submitted_exact:
        add("Yield as submitted", "Submitted exact yield", submitted_exact.get("yield"), "",
            f"{WORKBOOK} bands as submitted: exact convolution",
            percent_format(submitted_exact.get("yield")))
    _allocation_rows(add, document, unit)
    if monte_carlo:
        _monte_carlo_rows(add, "Yield", "", monte_carlo, unit,
                          _of(monte_carlo.get("bands") or simulated))
    exact = document.get("exact")
    if exact:
        bands = exact.get("bands") or simulated
        check = ("stage 1 linearised (can shift the yield)" if exact.get("linearised")
                 else "independent check of Monte Carlo (linear stack)")
        add("Exact", "Exact yield", exact.get("yield"), "", _of(bands, check),
            percent_format(exact.get("yield")))
        for key in ("mean", "std"):
            if key in exact:
                add("Exact", f"Exact {key}", exact[key], unit, _of(bands), OUTPUT_FORMAT)
    if document.get("stagger"):
        _stagger_rows(add, document["stagger"], monte_carlo.get("bands") or simulated,
                      monte_carlo.get("samples"))
    if document.get("stagger_design"):
        _stagger_design_rows(add, document["stagger_design"],
                             monte_carlo.get("bands") or simulated)
    profile = document.get("profile")
    if profile:
        add("Profile", "Equidistant modification", profile.get("equidistant_modification"), "mm",
            "optimised d_rrp", "0.0000")
        add("Profile", "Shift modification", profile.get("shift_modification"), "mm",
            "optimised d_rp", "0.0000")
        add("Profile", "Modification backlash", profile.get("backlash"), "arcmin", "", "0.0000")
    shares = sorted(document["contributors"], key=lambda c: c["variance_share"] or 0, reverse=True)
    add("Contributors", "Top contributors (variance share)", ", ".join(
        f"{c['id']} {100 * (c['variance_share'] or 0):.0f} %" for c in shares[:TOP_CONTRIBUTORS])
        + f" (of the {WORKBOOK} bands, linearised)")
    for note in notes:
        add("Notes", "Note", note)
    return rows


def _workbook_stack_rows(add, document: dict, unit: str) -> None:
    """The limits and the stack of the workbook bands: nominal, mean, worst case, RSS,
    modified RSS, six sigma."""
    limits = document["limits"]
    add("Limits", "Lower limit", limits["lower"], unit, "smallest acceptable output", OUTPUT_FORMAT)
    add("Limits", "Upper limit", limits["upper"], unit, "largest acceptable output", OUTPUT_FORMAT)
    for key, value in document["nominal"].items():
        add("Nominal", f"Nominal {key}", value, unit, "all deviations at zero", OUTPUT_FORMAT)
    for key, value in document["mean"].items():
        add("Mean", f"Mean {key}", value, unit,
            _of(WORKBOOK, "the expected output over the rows' distributions"), OUTPUT_FORMAT)
    # differs from the mean where the model is nonlinear (the stage-1 root term; docs/model.md 6.2)
    for key, value in document.get("at_mean_inputs", {}).items():
        add("At mean inputs", f"At mean inputs {key}", value, unit,
            _of(WORKBOOK, "the output with every row at its mean"), OUTPUT_FORMAT)
    wc = document["worst_case"]
    add("Worst case", "Worst case min", wc["min"], unit,
        _of(WORKBOOK, "every row at its unfavourable end"), OUTPUT_FORMAT)
    add("Worst case", "Worst case max", wc["max"], unit, _of(WORKBOOK), OUTPUT_FORMAT)
    for stage, ends in wc.get("stages", {}).items():
        if stage != "total":
            add("Worst case", f"Worst case {stage}", ends["min"], unit,
                _of(WORKBOOK, f"to {fmt(ends['max'])} {unit}"), OUTPUT_FORMAT)
            add("Worst case", f"Worst case {stage} max", ends["max"], unit, _of(WORKBOOK),
                OUTPUT_FORMAT)
    rss = document["rss"]
    add("RSS", "RSS mean", rss["mean"], unit, _of(WORKBOOK, "the expected output"),
        OUTPUT_FORMAT)
    add("RSS", "RSS sigma", rss["sigma"], unit, _of(WORKBOOK, "exact"), OUTPUT_FORMAT)
    add("RSS", f"RSS min (mean - {rss['k']:g} sigma)", rss["min"], unit, _of(WORKBOOK),
        OUTPUT_FORMAT)
    add("RSS", f"RSS max (mean + {rss['k']:g} sigma)", rss["max"], unit, _of(WORKBOOK),
        OUTPUT_FORMAT)
    mrss = document["modified_rss"]
    add("Modified RSS", "Correction factor Cf", mrss["factor"], "", "Drake, ch. 9", FACTOR_FORMAT)
    add("Modified RSS", "Modified RSS min", mrss["min"], unit, _of(WORKBOOK), OUTPUT_FORMAT)
    add("Modified RSS", "Modified RSS max", mrss["max"], unit, _of(WORKBOOK), OUTPUT_FORMAT)
    statistical = document["statistical"]
    add("Six sigma", "Cp", statistical["cp"], "", _of(WORKBOOK, "window / (6 sigma)"), "0.000")
    add("Six sigma", "Cpk", statistical["cpk"], "", _of(WORKBOOK, "nearest limit / (3 sigma)"),
        "0.000")
    add("Six sigma", "Predicted yield", statistical["predicted_yield"], "",
        _of(WORKBOOK, "normal approximation"), percent_format(statistical["predicted_yield"]))
    add("Six sigma", "Defects per million", statistical["dpmo"], "ppm", _of(WORKBOOK), "0")


def _allocation_rows(add, document: dict, unit: str) -> None:
    """The allocation (method, criterion, status, cost) and, where it succeeded, the stack of
    the allocated bands."""
    allocation = document.get("allocation")
    if allocation is not None:
        add("Allocation", "Method", allocation["method"])
        add("Allocation", "Criterion", allocation["criterion"])
        add("Allocation", "Status", allocation["status"])
        if allocation.get("cost") is not None:
            add("Allocation", "Cost", allocation["cost"], "", "sum of the rows' costs", "0.000")
        if allocation.get("message"):
            add("Allocation", "Message", allocation["message"])
    else:
        add("Allocation", "Method", "none", "", "evaluation only")
    achieved = _achieved(document)
    if achieved:
        verified = "verified by tolalloc.allocation"
        add("Allocated stack", "Allocated worst case min", achieved.get("worst_case_min"), unit,
            _of(ALLOCATED, verified), OUTPUT_FORMAT)
        add("Allocated stack", "Allocated worst case max", achieved.get("worst_case_max"), unit,
            _of(ALLOCATED), OUTPUT_FORMAT)
        add("Allocated stack", "Allocated RSS mean", achieved.get("mean"), unit,
            _of(ALLOCATED, "the expected output"), OUTPUT_FORMAT)
        add("Allocated stack", "Allocated RSS sigma", achieved.get("sigma"), unit,
            _of(ALLOCATED, "exact"), OUTPUT_FORMAT)
        add("Allocated stack", "Allocated predicted yield", achieved.get("predicted_yield"), "",
            _of(ALLOCATED, "normal approximation"),
            percent_format(achieved.get("predicted_yield")))


def _stagger_rows(add, stagger: dict, bands: str, samples: int | None) -> None:
    """The RV model's stagger: its angle, the yield with it and the stage-2 preload."""
    add("Stagger", "Stagger angle", stagger.get("angle"), "arcmin",
        _of(bands, "delta'; stage 2 becomes dphi2 - 4 delta'"), "0.0000")
    if "yield" in stagger:
        interval = stagger.get("yield_ci95") or [None, None]
        add("Stagger", "Yield with the stagger", stagger["yield"], "",
            _of(bands, yield_statement(stagger["yield"], interval, stagger.get("failures"),
                                       samples)
                + (f"; preload <= {fmt(stagger['max_preload'])} arcmin"
                   if stagger.get("max_preload") is not None else "")),
            percent_format(stagger["yield"]))
    preload = stagger.get("preload") or {}
    for key, label in (("mean", "Preload mean"), ("std", "Preload std"),
                       ("max", "Preload max")):
        if preload.get(key) is not None:
            add("Stagger", label, preload[key], "arcmin", _of(bands, "stage-2 preload"),
                "0.0000")
    for key, label, note in (
            ("fraction_preloaded", "Fraction preloaded", "share of units with preload > 0"),
            ("fraction_over_max_preload", "Fraction over max preload",
             "share of units with preload > max_preload")):
        if preload.get(key) is not None:
            add("Stagger", label, preload[key], "", _of(bands, note),
                percent_format(preload[key]))


def _stagger_design_rows(add, design: dict, bands: str) -> None:
    """The stagger designer's angle for the target share of units (Settings stagger_fraction,
    max_preload) and what it achieves."""
    section = "Stagger design"
    add(section, "Design feasible", "yes" if design.get("feasible") else "no", "",
        _of(bands, "an angle frees the share of units of clearance within the preload limit"))
    add(section, "Design stagger angle", design.get("angle"), "arcmin",
        _of(bands, "smallest delta' that removes the stage-2 clearance in the target share"),
        "0.0000")
    add(section, "Design target fraction", design.get("fraction"), "",
        "share of units to free of stage-2 clearance (Settings stagger_fraction)",
        percent_format(design.get("fraction")))
    add(section, "Design clearance removed", design.get("clearance_removed"), "",
        _of(bands, "share of units with no stage-2 clearance at that angle"),
        percent_format(design.get("clearance_removed")))
    add(section, "Design preload fraction", design.get("preload_fraction"), "",
        "share of units that must stay within the preload limit",
        percent_format(design.get("preload_fraction")))
    add(section, "Design max preload", design.get("max_preload"), "arcmin",
        "preload limit (Settings max_preload)", "0.0000")
    add(section, "Design preload quantile", design.get("preload_quantile"), "arcmin",
        _of(bands, "preload not exceeded by the preload fraction of units"), "0.0000")
    add(section, "Design preload max", design.get("preload_max"), "arcmin",
        _of(bands, "largest preload in the samples"), "0.0000")
    add(section, "Design over max preload", design.get("over_max_preload"), "",
        _of(bands, "share of units with preload > max preload"),
        percent_format(design.get("over_max_preload")))
    add(section, "Design best angle", design.get("best_angle"), "arcmin",
        _of(bands, "angle with the largest share of units clearance-free and within the "
            "preload limit"), "0.0000")
    add(section, "Design best fraction", design.get("best_fraction"), "",
        _of(bands, "that share"), percent_format(design.get("best_fraction")))
    add(section, "Design samples", design.get("samples"), "", _of(bands, "own samples"),
        "#,##0")
    if design.get("message"):
        add(section, "Design message", design["message"])


def _summary_heading(book: Book, ws: Worksheet, rows: list[list], document: dict,
                     simulated: str, source: Path, provenance: str) -> None:
    """Rows 1 to 3: the verdict in words on its colour (or a plain title without one), what
    the sheet shows and of which bands, the units and provenance; the verdicts' cells of the
    table on their colours."""
    unit = document["unit"]
    verdict = document.get("verdict")
    allocated_verdict = document.get("allocated_verdict")
    yields = bool(document.get("monte_carlo") or document.get("exact"))
    submitted = document.get("submitted_monte_carlo") or document.get("submitted_exact")
    explanation = ("The stack evaluated by tolalloc (worst case, RSS, six sigma"
                   + (", allocation" if allocation_ran(document) else "")
                   + (", Monte Carlo yield" if "monte_carlo" in document else "")
                   + "). Worst case, RSS and six sigma are of the workbook bands"
                   + ("; Yield as submitted is of the workbook bands, Yield of the allocated "
                      "bands" if submitted else
                      f"; the yield is of the {simulated} bands" if yields else "")
                   + (" (Allocated stack: the new bands)" if _achieved(document) else "")
                   + ". Values are the tool's; blue bold cells are live formulas.")
    how = f"Output unit: {unit}; lengths in mm unless a row says otherwise. " + provenance
    if verdict:
        status = verdict["status"]
        actions = " ".join(verdict.get("actions") or ())
        allocated_text = (f"Allocated bands: {allocated_verdict['status'].upper()}: "
                          f"{allocated_verdict['reason']} " if allocated_verdict else "")
        heading(ws, f"{status.upper()}: {verdict['reason']}",
                (f"Next: {actions} " if actions else "") + allocated_text + explanation,
                f"tolalloc results of {source.name}. {how}",
                span=5, title_font=VERDICT_TITLE_FONTS[status],
                title_fill=VERDICT_FILLS[status])
        for index, row in enumerate(rows, start=HEADER_ROW + 1):
            if row[1] in ("Verdict", "Allocated verdict") and row[2] in VERDICT_FILLS:
                book.style(ws.cell(row=index, column=3), font=VERDICT_FONTS[row[2]],
                           fill=VERDICT_FILLS[row[2]])
    else:
        heading(ws, f"tolalloc results: {source.name}", explanation, how, span=5)


def _summary_live(book: Book, ws: Worksheet, result: RunResult, left: int) -> None:
    """The current bands with live stack formulas, to the right of the Summary table."""
    book.put(ws, HEADER_ROW - 1, left, "Stack of the current (workbook) bands, live: edit a "
             "yellow Lower or Upper and the blue results to the right recalculate (root-term "
             "rows need a re-run).", font=SECTION_FONT)
    band_table_and_results(book, ws, HEADER_ROW, left, result.stack, result.evaluation)
