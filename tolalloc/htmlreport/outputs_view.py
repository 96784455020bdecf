"""What the report shows of a run with several outputs (the document's ``outputs`` section,
:func:`tolalloc.report.outputs_to_dict`): the roll-up, one row per output worst first, the
joint yield, the joint allocation's bands and windows, and per output the view of its own
run document (:func:`.view.run_view`, keyed under ``outputs.runs.N.document.``).

Like :mod:`.view` it computes nothing: every number is a document value formatted by the
workbook's rules and tagged with its dotted document key."""
from __future__ import annotations

from .formatting import FORMATS, Number, number
from .view import STATUS_LABELS, run_view


def _output_document(section: dict, name: str) -> tuple[int, dict]:
    for i, entry in enumerate(section["runs"]):
        if entry["name"] == name:
            return i, entry["document"]
    raise KeyError(name)


def rollup_view(document: dict) -> list[dict]:
    """The roll-up's rows in the document's order (worst first): window, the output's RSS
    mean and sigma (workbook bands), its verdict as submitted and, where the joint allocation
    succeeded, on the allocated bands, each with the yield it judged and its 95 % interval,
    and its share outside its window in the joint Monte Carlo."""
    section = document["outputs"]
    rows = []
    for k, entry in enumerate(section["rollup"]):
        i, single = _output_document(section, entry["name"])
        own = f"outputs.runs.{i}.document."
        top = f"outputs.rollup.{k}."
        rss = single.get("rss") or {}
        rows.append({
            "name": entry["name"], "anchor": f"output-{i + 1}", "unit": entry.get("unit") or "",
            "lower": number(entry.get("lower_limit"), "fixed", top + "lower_limit"),
            "upper": number(entry.get("upper_limit"), "fixed", top + "upper_limit"),
            "mean": number(rss.get("mean"), "fixed", own + "rss.mean"),
            "sigma": number(rss.get("sigma"), "fixed", own + "rss.sigma"),
            "submitted": _judged(entry, single, top, own, "", "verdict"),
            "allocated": (_judged(entry, single, top, own, "allocated_", "allocated_verdict")
                          if entry.get("allocated_status") else None),
            "joint_failure": number(entry.get("joint_failure"), "share", top + "joint_failure"),
        })
    return rows


def _judged(entry: dict, single: dict, top: str, own: str, prefix: str, verdict_key: str):
    """One verdict of a roll-up row: its status, the yield it judged (the roll-up's) and that
    yield's 95 % interval (the output's own verdict's)."""
    status = str(entry.get(prefix + "status") or "").lower()
    low, high = (single.get(verdict_key) or {}).get("yield_ci95") or (None, None)
    return {"status": status or "unknown", "label": STATUS_LABELS.get(status, "NO VERDICT"),
            "yield": number(entry.get(prefix + "yield"), "share", top + prefix + "yield"),
            "method": entry.get(prefix + "yield_method") or "",
            "low": number(low, "share", f"{own}{verdict_key}.yield_ci95.0"),
            "high": number(high, "share", f"{own}{verdict_key}.yield_ci95.1")}


def joint_view(section: dict, key: str) -> dict | None:
    """The joint yield ``outputs.<key>`` (Monte Carlo with its interval, or exact)."""
    joint = section.get(key)
    if not joint:
        return None
    low, high = joint.get("interval") or (None, None)
    prefix = f"outputs.{key}."
    return {"method": joint.get("method") or "",
            "yield": number(joint.get("yield"), "share", prefix + "yield"),
            "low": number(low, "share", prefix + "interval.0"),
            "high": number(high, "share", prefix + "interval.1"),
            "confidence": number(joint.get("confidence"), "share", prefix + "confidence"),
            "samples": number(joint.get("samples") or None, "count", prefix + "samples"),
            "worst": joint.get("worst") or "",
            "failures": [(name, number(value, "share", f"{prefix}failures.{name}"))
                         for name, value in (joint.get("failures") or {}).items()]}


def _ppm(value, key: str) -> Number:
    """A share of the document shown in ppm (3 significant digits, as the run summary)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return number(None)
    return Number(value, FORMATS["ppm3"](value * 1e6), key, factor=1e6)


def joint_rare_view(section: dict) -> dict | None:
    """Bounds on the joint failure rate from every output's rare-event yield
    (``outputs.joint_rare``), in ppm."""
    bounds = section.get("joint_rare")
    if not bounds:
        return None
    low, high = bounds.get("interval") or (None, None)
    prefix = "outputs.joint_rare."
    return {"low": _ppm(bounds.get("failure_low"), prefix + "failure_low"),
            "high": _ppm(bounds.get("failure_high"), prefix + "failure_high"),
            "interval_low": _ppm(low, prefix + "interval.0"),
            "interval_high": _ppm(high, prefix + "interval.1"),
            "confidence": number(bounds.get("confidence"), "share", prefix + "confidence"),
            "worst": bounds.get("worst") or ""}


def joint_verdict_view(section: dict) -> dict | None:
    """The joint yield against the Settings' joint_yield_target (``outputs.joint_verdict``)."""
    verdict = section.get("joint_verdict")
    if not verdict:
        return None
    status = str(verdict.get("status") or "").lower()
    return {"status": status or "unknown", "label": STATUS_LABELS.get(status, "NO VERDICT"),
            "reason": verdict.get("reason") or "", "actions": list(verdict.get("actions") or []),
            "target": number(verdict.get("yield_target"), "share",
                             "outputs.joint_verdict.yield_target")}


def allocation_view(section: dict) -> dict | None:
    """The joint allocation: status and message, old -> new band per row (in mm) and each
    output's stack on the new bands with its margins."""
    allocation = section.get("allocation")
    if not allocation:
        return None
    prefix = "outputs.allocation."
    optimal = allocation.get("status") == "optimal"
    rows = []
    for j, row in enumerate(allocation.get("rows") or []):
        key = f"{prefix}rows.{j}."
        rows.append({"id": row.get("id"),
                     "old": (number(row.get("old_lower"), "fixed", key + "old_lower"),
                             number(row.get("old_upper"), "fixed", key + "old_upper")),
                     "new": (number(row.get("lower"), "fixed", key + "lower"),
                             number(row.get("upper"), "fixed", key + "upper"))
                     if optimal else None,
                     "cost": number(row.get("cost"), "fixed", key + "cost"),
                     "locked": bool(row.get("locked")), "at_limit": row.get("at_limit") or "",
                     "kept": bool(row.get("kept")), "reason": row.get("reason") or ""})
    windows = []
    for k, output in enumerate(allocation.get("outputs") or []):
        key = f"{prefix}outputs.{k}."
        windows.append({"name": output.get("name"), "binds": bool(output.get("binds")),
                        **{field: number(output.get(field), "fixed", key + field)
                           for field in ("worst_case_min", "worst_case_max", "mean", "sigma",
                                         "lower_margin", "upper_margin")}})
    return {"method": allocation.get("method") or "", "criterion": allocation.get("criterion")
            or "", "status": allocation.get("status") or "", "optimal": optimal,
            "message": allocation.get("message") or "", "solver": allocation.get("solver") or "",
            "cost": number(allocation.get("cost"), "fixed", prefix + "cost"),
            "rows": rows, "windows": windows}


def outputs_view(document: dict) -> dict | None:
    """The view of a run with several outputs, None for a run of one output."""
    section = document.get("outputs")
    if not isinstance(section, dict) or not section.get("rollup"):
        return None
    rollup = rollup_view(document)
    entries = []
    for i, entry in enumerate(section["runs"]):
        # the verdict's rule is said once, in the first output's section
        view = run_view(entry["document"], f"outputs.runs.{i}.document.", explain=i == 0)
        view["anchor"] = f"output-{i + 1}-"
        # its own run allocates nothing ("set the Settings key 'method'" would mislead): the
        # joint allocation, shown once above the outputs, made its bands
        view["allocation"] = None
        entries.append({"name": entry["name"], "anchor": f"output-{i + 1}", "run": view})
    order = {row["name"]: k for k, row in enumerate(rollup)}
    entries.sort(key=lambda e: order.get(e["name"], len(order)))
    stack_rows = len((section["runs"][0]["document"].get("contributors") or [])
                     if section["runs"] else [])
    return {"count": len(rollup), "rows": stack_rows, "rollup": rollup,
            "joint": joint_view(section, "joint"), "exact": joint_view(section, "joint_exact"),
            "verdict": joint_verdict_view(section), "rare": joint_rare_view(section),
            "allocation": allocation_view(section),
            "warnings": [str(w) for w in section.get("warnings") or []],
            "units": sorted({row["unit"] for row in rollup if row["unit"]}),
            "allocated": any(row["allocated"] for row in rollup),
            "entries": entries}
