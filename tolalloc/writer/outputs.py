"""The result sheets of a workbook with several outputs (tolalloc.pipeline.run_outputs): the
roll-up, the joint yield and the joint verdict on the Summary and, where the joint allocation
ran, its bands and its quantities on the Allocation sheet (each output's own run has its own
sheets, ``Output N Summary`` and so on: tolalloc.writer.workbook).

Every number is read from the run document (:func:`tolalloc.report.outputs_to_dict`): the
roll-up's order and verdicts from ``outputs.rollup``, each output's stack numbers from its own
document in ``outputs.runs``, the joint yield from ``outputs.joint`` / ``outputs.joint_exact``
and the bands from ``outputs.allocation``; nothing is computed here."""
from __future__ import annotations

from openpyxl.worksheet.worksheet import Worksheet

from ..formatting import percent, percent_format, ppm
from ..sheets import (HEADER_ROW, NOTE_FONT, OUTPUT_FORMAT, SECTION_FONT, YIELD_FORMAT, Book,
                      Column, Styled, heading, wrapped)
from .common import MM_BAND_FORMAT

#: the text of a number the run did not compute (the joint exact yield of non-normal rows)
NOT_COMPUTED = "n/a"
#: a new band of a joint allocation that did not succeed
NOT_ALLOCATED = "not allocated"

ROLLUP_TABLE = "Roll-up"
JOINT_TABLE = "Joint yield"
BANDS_TABLE = "Bands"
WINDOWS_TABLE = "Windows"
JOINT_VERDICT_TABLE = "Joint verdict"
JOINT_RARE_TABLE = "Joint failure"
JOINT_ALLOCATION_TABLE = "Joint allocation"

ROLLUP_COLUMNS = (
    Column("Output", 16), Column("Verdict as submitted", 10), Column("Verdict allocated", 10),
    Column("Lower limit", 11, OUTPUT_FORMAT),
    Column("Upper limit", 11, OUTPUT_FORMAT), Column("Unit", 6),
    Column("Worst case min", 12, OUTPUT_FORMAT), Column("Worst case max", 12, OUTPUT_FORMAT),
    Column("RSS mean", 11, OUTPUT_FORMAT), Column("RSS sigma", 11, OUTPUT_FORMAT),
    Column("RSS min (mean - k sigma)", 13, OUTPUT_FORMAT),
    Column("RSS max (mean + k sigma)", 13, OUTPUT_FORMAT), Column("k", 5, "0.0#"),
    Column("Cpk", 8, "0.000"), Column("Monte Carlo yield", 12, YIELD_FORMAT),
    Column("Yield 95 % low", 12, YIELD_FORMAT), Column("Yield 95 % high", 12, YIELD_FORMAT),
    Column("Samples", 10, "#,##0"), Column("Exact yield", 12, YIELD_FORMAT),
    Column("Outside in the joint run", 13, YIELD_FORMAT), Column("Number", 8, "0"),
    Column("Stage", 8))
JOINT_COLUMNS = (Column("Joint yield", 16), Column("Yield", 11, YIELD_FORMAT),
                 Column("Interval low", 11, YIELD_FORMAT),
                 Column("Interval high", 11, YIELD_FORMAT), Column("Confidence", 10, "0%"),
                 Column("Samples", 10, "#,##0"), Column("Fails most often", 16))
BANDS_COLUMNS = (Column("ID", 14), Column("Old lower [mm]", 12, MM_BAND_FORMAT),
                 Column("Old upper [mm]", 12, MM_BAND_FORMAT),
                 Column("New lower [mm]", 12, MM_BAND_FORMAT),
                 Column("New upper [mm]", 12, MM_BAND_FORMAT),
                 Column("New width [mm]", 12, MM_BAND_FORMAT), Column("Cost", 10, "0.000"),
                 Column("Locked", 8), Column("At limit", 14), Column("Kept", 8),
                 Column("Why kept", 30))
#: the joint verdict (document["outputs"]["joint_verdict"]) and the joint allocation's own
#: quantities, one a row (read back by tolalloc.htmlreport.readback)
JOINT_VERDICT_COLUMNS = (Column("Joint verdict", 16), Column("Value", 14))
JOINT_ALLOCATION_COLUMNS = (Column("Joint allocation", 14), Column("Value", 12))
#: the bounds on the joint failure rate from every output's rare-event yield
#: (document["outputs"]["joint_rare"]), shares, one a row
JOINT_RARE_COLUMNS = (Column("Joint failure", 22), Column("Value", 12, "0.000E+00"))
WINDOWS_COLUMNS = (Column("Output", 16), Column("Worst case min", 12, OUTPUT_FORMAT),
                   Column("Worst case max", 12, OUTPUT_FORMAT), Column("Mean", 11, OUTPUT_FORMAT),
                   Column("Sigma", 11, OUTPUT_FORMAT),
                   Column("Lower margin", 12, OUTPUT_FORMAT),
                   Column("Upper margin", 12, OUTPUT_FORMAT), Column("Binds", 8))


def _share(value):
    """A yield cell: the share with the format that shows it as the summary does."""
    return NOT_COMPUTED if value is None else Styled(value, percent_format(value))


def _bands_simulated(section: dict) -> str:
    """Which bands every output was run on (tolalloc.pipeline.run_outputs): the allocated
    ones where the joint allocation succeeded, else the workbook's."""
    allocation = section.get("allocation")
    return ("the allocated bands" if allocation and allocation["status"] == "optimal"
            else "the workbook bands")


def rollup_rows(section: dict) -> list[list]:
    """The roll-up table's rows, worst first (the document's ``outputs.rollup`` order); the
    last column the output's number (its place in ``outputs.runs``, from 1; its own sheets
    are ``Output N ...``)."""
    documents = {entry["name"]: entry["document"] for entry in section["runs"]}
    numbers = {entry["name"]: k for k, entry in enumerate(section["runs"], start=1)}
    rows = []
    for entry in section["rollup"]:
        single = documents[entry["name"]]
        worst, rss = single["worst_case"], single["rss"]
        mc = single.get("monte_carlo") or {}
        low, high = mc.get("yield_ci95") or (None, None)
        exact = single.get("exact")
        allocated = entry.get("allocated_status")
        rows.append([entry["name"], entry["status"],
                     NOT_COMPUTED if allocated is None else allocated, entry["lower_limit"],
                     entry["upper_limit"], entry["unit"], worst["min"], worst["max"],
                     rss["mean"], rss["sigma"], rss["min"], rss["max"], rss["k"],
                     (single.get("statistical") or {}).get("cpk", NOT_COMPUTED),
                     _share(mc.get("yield")), _share(low), _share(high),
                     mc.get("samples", NOT_COMPUTED),
                     _share(None if exact is None else exact["yield"]),
                     _share(entry["joint_failure"]), numbers[entry["name"]],
                     entry.get("stage") or ""])
    return rows


def joint_rows(section: dict) -> list[list]:
    """The joint yield by Monte Carlo and, for normal rows, exactly."""
    joint = section["joint"]
    low, high = joint["interval"] or (None, None)
    rows = [[f"all outputs ({joint['method']})", _share(joint["yield"]), _share(low),
             _share(high), joint["confidence"], joint["samples"], joint["worst"]]]
    exact = section.get("joint_exact")
    if exact is not None:
        rows.append([f"all outputs ({exact['method']})", _share(exact["yield"]), NOT_COMPUTED,
                     NOT_COMPUTED, NOT_COMPUTED, NOT_COMPUTED, exact["worst"]])
    return rows


def outputs_summary_sheet(book: Book, ws: Worksheet, document: dict, provenance: str,
                          notes: list[str]) -> None:
    """The Summary of a run with several outputs: the roll-up, the joint yield, the notes."""
    section = document["outputs"]
    count = len(section["rollup"])
    joint = section["joint"]
    heading(ws, f"{count} outputs: joint yield {_headline(joint)}, fails most often: "
            f"{joint['worst'] or 'none'}",
            "One row per output, worst first (verdict fail, at-risk, pass, then the lower "
            "yield; the allocated bands' verdict where the joint allocation succeeded). Each "
            "output is run as a workbook of its own, the joint allocation as its own: its "
            "verdict as submitted judges the workbook bands, its verdict allocated the "
            "allocated ones ('n/a' without a joint allocation that succeeded). The worst case, "
            "RSS and Cpk are of the workbook bands, the Monte Carlo and exact yields of "
            f"{_bands_simulated(section)}. 'Outside in the joint run' "
            "is the share of the joint Monte Carlo's samples outside that output's window; "
            f"'{NOT_COMPUTED}' marks a number the run did not compute. The joint yield is the "
            "share of units with every output inside its window at once; its exact value is "
            "computed where every row is normal. 'Number' is the output's row on the Outputs "
            "sheet: the sheets 'Output N Summary', 'Output N Yield', ... hold output N's own "
            "run as the results workbook of that output alone would (its allocation the joint "
            "one).", provenance, span=10)
    rollup = book.table(ws, ROLLUP_TABLE, HEADER_ROW, 1, ROLLUP_COLUMNS, rollup_rows(section))
    row = rollup.header_row + rollup.rows + 2
    joint_table = book.table(ws, JOINT_TABLE, row, 1, JOINT_COLUMNS, joint_rows(section))
    row = joint_table.header_row + joint_table.rows + 2
    joint_verdict = section.get("joint_verdict")
    if joint_verdict is not None:
        book.put(ws, row, 1, f"Joint verdict: {joint_verdict['status'].upper()}",
                 font=SECTION_FONT)
        wrapped(ws, row + 1, 1, 10, " ".join([joint_verdict["reason"][:1].upper()
                                              + joint_verdict["reason"][1:],
                                              *joint_verdict["actions"]]), NOTE_FONT)
        table = book.table(ws, JOINT_VERDICT_TABLE, row + 3, 1, JOINT_VERDICT_COLUMNS,
                           joint_verdict_rows(joint_verdict))
        row = table.header_row + table.rows + 2
    bounds = section.get("joint_rare")
    if bounds is not None:
        low, high = bounds["interval"]
        book.put(ws, row, 1, f"Joint failure {ppm(bounds['failure_low'])} .. "
                 f"{ppm(bounds['failure_high'])} (rare-event)", font=SECTION_FONT)
        wrapped(ws, row + 1, 1, 10, "Bounds on the share of units with some output outside "
                "its window, from each output's own rare-event failure rate: at least the "
                "largest, at most their sum, whatever the outputs share; with the outputs' "
                f"intervals {ppm(low)} .. {ppm(high)}, at a confidence of at least "
                f"{percent(bounds['confidence'])} (Bonferroni over the sampled sides).",
                NOTE_FONT)
        table = book.table(ws, JOINT_RARE_TABLE, row + 3, 1, JOINT_RARE_COLUMNS,
                           joint_rare_rows(bounds))
        row = table.header_row + table.rows + 2
    allocation = section.get("allocation")
    if allocation is not None:
        book.put(ws, row, 1, "Joint allocation", font=SECTION_FONT)
        wrapped(ws, row + 1, 1, 10, f"{allocation['status']}: {allocation['message']}",
                NOTE_FONT)
        row += 3
    if notes:
        book.put(ws, row, 1, "Notes", font=SECTION_FONT)
        for offset, text in enumerate(notes, start=1):
            wrapped(ws, row + offset, 1, 10, text, NOTE_FONT)


def joint_verdict_rows(verdict: dict) -> list[list]:
    """The joint verdict's quantities: status, what decided it, of which bands, the yield it
    judged with its interval, the target, the reason and each next step and note."""
    low, high = verdict.get("yield_ci95") or (None, None)
    return ([["Status", verdict["status"]], ["Decided by", verdict["basis"]],
             ["Bands", verdict["bands"]], ["Yield method", verdict.get("yield_method") or ""],
             ["Yield", _share(verdict.get("yield"))], ["Yield 95 % low", _share(low)],
             ["Yield 95 % high", _share(high)],
             ["Yield target", _share(verdict["yield_target"])],
             ["Reason", verdict["reason"]]]
            + [["Next step", action] for action in verdict.get("actions") or ()]
            + [["Verdict note", note] for note in verdict.get("notes") or ()])


def joint_rare_rows(bounds: dict) -> list[list]:
    """The joint failure bounds' quantities: the bounds, their interval and its confidence,
    the largest output and each output's own rate."""
    low, high = bounds["interval"]
    return ([["Failure at least", bounds["failure_low"]],
             ["Failure at most", bounds["failure_high"]], ["Interval low", low],
             ["Interval high", high], ["Confidence at least", bounds["confidence"]],
             ["Largest", bounds["worst"] or ""]]
            + [[f"Rate {name}", rate] for name, rate in bounds["rates"].items()])


def _headline(joint: dict) -> str:
    low, high = joint["interval"] or (None, None)
    text = percent(joint["yield"])
    return text if low is None else f"{text} ({percent(low)} .. {percent(high)})"


def band_rows(allocation: dict) -> list[list]:
    """Old -> new band per row; the new columns say so where the allocation did not succeed."""
    optimal = allocation["status"] == "optimal"
    rows = []
    for r in allocation["rows"]:
        new = ([r["lower"], r["upper"], r["width"], r["cost"]] if optimal
               else [NOT_ALLOCATED] * 4)
        rows.append([r["id"], r["old_lower"], r["old_upper"], *new,
                     "yes" if r["locked"] else "no", r["at_limit"] or "",
                     "yes" if r["kept"] else "no", r["reason"] or ""])
    return rows


def window_rows(allocation: dict) -> list[list]:
    """Each output's stack on the allocated bands, and whether its window binds."""
    return [[o["name"], o["worst_case_min"], o["worst_case_max"], o["mean"], o["sigma"],
             o["lower_margin"], o["upper_margin"], "yes" if o["binds"] else "no"]
            for o in allocation["outputs"]]


def outputs_allocation_sheet(book: Book, ws: Worksheet, document: dict, provenance: str) -> None:
    """The joint allocation (document["outputs"]["allocation"]): its bands and its windows."""
    allocation = document["outputs"]["allocation"]
    optimal = allocation["status"] == "optimal"
    explanation = ("Bands in mm, old (the workbook's) -> new (allocated for every output's "
                   "window at once); below, each output's stack on the new bands and its "
                   "margins to its window (in the output's unit). Copy the new bands into the "
                   "Contributors sheet to adopt them." if optimal else
                   f"The allocation is {allocation['status']}: no band is new "
                   f"('{NOT_ALLOCATED}'), and every output was run on the workbook's bands "
                   "(in mm here).")
    heading(ws, f"Joint {allocation['method']} allocation ({allocation['criterion']}): "
            f"{allocation['status']}", f"{allocation['message']} {explanation}", provenance,
            span=10)
    bands = book.table(ws, BANDS_TABLE, HEADER_ROW, 1, BANDS_COLUMNS, band_rows(allocation))
    row = bands.header_row + bands.rows + 2
    if optimal and allocation["outputs"]:
        windows = book.table(ws, WINDOWS_TABLE, row, 1, WINDOWS_COLUMNS,
                             window_rows(allocation))
        row = windows.header_row + windows.rows + 2
    book.table(ws, JOINT_ALLOCATION_TABLE, row, 1, JOINT_ALLOCATION_COLUMNS,
               allocation_rows(allocation))


def allocation_rows(allocation: dict) -> list[list]:
    """The joint allocation's own quantities: method, criterion, status, cost, solver, the
    message and each attempt."""
    cost = allocation.get("cost")
    return ([["Method", allocation["method"]], ["Criterion", allocation["criterion"]],
             ["Status", allocation["status"]],
             ["Cost", NOT_COMPUTED if cost is None else cost],
             ["Solver", allocation.get("solver") or ""], ["Message", allocation["message"]]]
            + [["Attempt", attempt] for attempt in allocation.get("attempts") or ()])
