"""What the templates show: a run document (or a batch) turned into rows of formatted numbers.

The view does no statistics of its own. Every number is a document value formatted by the
workbook's rules (:mod:`.formatting`) and tagged with its document key. The few values it
derives are marked ``derived`` and are closed forms of document values, with the formula of
:func:`tolalloc.stack.analyse`:

* Cp = (U - L) / (6 sigma) and Cpk = min(U - mean, mean - L) / (3 sigma) of the allocated
  bands, from ``allocation.achieved`` mean and sigma (the document gives them for the
  workbook bands only);
* the expected share outside each limit under the normal approximation, Phi(-z) with
  z = (mean - L) / sigma and (U - mean) / sigma (the document gives z for the workbook bands,
  mean and sigma for the allocated ones);
* ppm = share x 1e6, and a band's width change new / old - 1 (the writer's display formula).

Which bands a number describes is said with it: the workbook's (the stack statistics of the
sheet) or the allocated ones (where an allocation succeeded; the yield of a run describes the
bands in ``monte_carlo.bands``).
"""
from __future__ import annotations

import math

from ..distributions import normal_cdf
from ..rare import band_position, method_words
from ..units import LENGTH_UNITS
from . import formatting
from .formatting import DASH, Number, number, plain

#: rows shown by name in the Pareto before the rest are summed as "others"
PARETO_ROWS = 30
STATUS_LABELS = {"pass": "PASS", "at-risk": "AT RISK", "fail": "FAIL"}
WORKBOOK, ALLOCATED = "workbook", "allocated"


def _get(document: dict, path: str, default=None):
    value = document
    for part in path.split("."):
        if isinstance(value, dict):
            value = value.get(part)
        elif isinstance(value, list) and part.isdigit() and int(part) < len(value):
            value = value[int(part)]
        else:
            return default
        if value is None:
            return default
    return value


class _Keyed:
    """number() with document keys under a prefix (``files.0.document.`` in a batch)."""

    def __init__(self, document: dict, prefix: str = ""):
        self.document, self.prefix = document, prefix

    def __call__(self, path: str, style: str = "fixed") -> Number:
        return number(_get(self.document, path), style, self.prefix + path)

    def derived(self, value, style: str = "fixed") -> Number:
        return number(value, style, None, derived=True)


def normal_statistics(mean, sigma, lower, upper) -> dict | None:
    """Cp, Cpk and the expected shares below / above the window of N(mean, sigma^2)
    (tolalloc.stack.analyse's formulas); None without a positive sigma and finite limits."""
    if None in (mean, sigma, lower, upper) or not sigma > 0:
        return None
    z_lower, z_upper = (mean - lower) / sigma, (upper - mean) / sigma
    return {"cp": (upper - lower) / (6.0 * sigma), "cpk": min(z_lower, z_upper) / 3.0,
            "below": normal_cdf(-z_lower), "above": normal_cdf(-z_upper)}


def _row_unit(contributor: dict) -> tuple[str, float]:
    unit = contributor.get("input_unit") or "mm"
    return unit, LENGTH_UNITS.get(unit, 1.0)


def verdict_view(document: dict, keyed: _Keyed, key: str = "verdict") -> dict:
    """The verdict of the design as submitted (``verdict``), with the allocated bands'
    (``allocated_verdict``) under ``allocated`` where the source has one."""
    verdict = document.get(key) or {}
    status = str(verdict.get("status") or "").lower()
    view = {"present": status in STATUS_LABELS, "status": status or "unknown",
            "label": STATUS_LABELS.get(status, "NO VERDICT"),
            "reason": verdict.get("reason") or (
                "" if status else "This source records no verdict."),
            "actions": list(verdict.get("actions") or []),
            "notes": list(verdict.get("notes") or []), "basis": verdict.get("basis"),
            "bands": verdict.get("bands"), "target": keyed(f"{key}.yield_target", "share"),
            "yield": keyed(f"{key}.yield", "share"),
            # a Monte Carlo without a failure shows its interval's lower end, not 100 % (a
            # worst case inside the window proves 100 %)
            "no_failure": (verdict.get("yield") == 1 and verdict.get("basis") != "worst-case"
                           and (verdict.get("yield_ci95") or [1])[0] < 1),
            "yield_low": keyed(f"{key}.yield_ci95.0", "share"),
            "worst_case": (keyed(f"{key}.worst_case.min"), keyed(f"{key}.worst_case.max")),
            "allocated": None}
    view["figures"] = _design_figures(document, keyed, key)
    if key == "verdict" and document.get("allocated_verdict"):
        allocated = verdict_view(document, keyed, "allocated_verdict")
        view["allocated"] = allocated if allocated["present"] else None
    return view


def _design_figures(document: dict, keyed: _Keyed, key: str) -> dict:
    """Cpk and ppm per side of the bands a verdict judges: the workbook's (``statistical``
    Cpk; ppm of ``submitted_monte_carlo``, else of ``monte_carlo`` or ``exact`` where they
    are of the workbook bands) or the allocated ones (Cpk derived from
    ``allocation.achieved``; ppm of ``monte_carlo`` or ``exact``)."""
    allocated = key == "allocated_verdict"
    sources = (["monte_carlo", "exact"] if allocated else
               ["submitted_monte_carlo", "submitted_exact", "monte_carlo", "exact"])
    wanted = ALLOCATED if allocated else WORKBOOK
    source = next((name for name in sources if isinstance(document.get(name), dict)
                   and (document[name].get("bands") or WORKBOOK) == wanted), None)
    if allocated:
        achieved = _get(document, "allocation.achieved") or {}
        limits = document.get("limits") or {}
        stats = normal_statistics(achieved.get("mean"), achieved.get("sigma"),
                                  limits.get("lower"), limits.get("upper"))
        cpk = keyed.derived(stats and stats["cpk"], "fixed3")
    else:
        cpk = keyed("statistical.cpk", "fixed3")
    return {"cpk": cpk, "source": source,
            "below": _ppm(keyed, f"{source}.below_lower") if source else number(None),
            "above": _ppm(keyed, f"{source}.above_upper") if source else number(None)}


def submitted_view(document: dict, keyed: _Keyed) -> dict | None:
    """The Monte Carlo yield of the workbook bands as submitted where the run also simulated
    allocated bands (``submitted_monte_carlo``), else None (``monte_carlo`` is theirs)."""
    mc = document.get("submitted_monte_carlo")
    if not mc:
        return None
    return {"yield": keyed("submitted_monte_carlo.yield", "share"),
            "low": keyed("submitted_monte_carlo.yield_ci95.0", "share"),
            "high": keyed("submitted_monte_carlo.yield_ci95.1", "share"),
            "no_failure": mc.get("failures") == 0}


def headline_view(document: dict, keyed: _Keyed) -> dict:
    """The stack statistics, one column per set of bands."""
    allocation = document.get("allocation") or {}
    achieved = allocation.get("achieved") if allocation.get("status") == "optimal" else None
    limits = document.get("limits") or {}
    lower, upper = limits.get("lower"), limits.get("upper")
    columns = [WORKBOOK] + ([ALLOCATED] if achieved else [])
    rows = []

    def row(label, note, workbook, allocated=None, pair=False):
        rows.append({"label": label, "note": note, "pair": pair,
                     "cells": [workbook] + ([allocated] if achieved else [])})

    empty = number(None)
    row("Nominal", "every deviation zero", keyed("nominal.total"),
        keyed("nominal.total") if achieved else None)
    if "at_mean_inputs" in document:
        row("Output at the mean inputs", "every row at its mean",
            keyed("at_mean_inputs.total"), empty)
        row("Mean output", "expected value", keyed("mean.total"), empty)
    else:
        row("Mean output", "expected value", keyed("mean.total"), empty)
    row("Worst case", "every row at its unfavourable end",
        (keyed("worst_case.min"), keyed("worst_case.max")),
        (keyed("allocation.achieved.worst_case_min"), keyed("allocation.achieved.worst_case_max")),
        pair=True)
    k = _get(document, "rss.k")
    row(f"RSS (mean \u2213 {k:g} sigma)" if isinstance(k, (int, float)) else "RSS",
        "statistical stack", (keyed("rss.min"), keyed("rss.max")), (empty, empty), pair=True)
    row("Mean (RSS)", "the expected output", keyed("statistical.mean"),
        keyed("allocation.achieved.mean"))
    row("Sigma", "of the output", keyed("statistical.sigma"), keyed("allocation.achieved.sigma"))
    allocated = (normal_statistics(achieved.get("mean"), achieved.get("sigma"), lower, upper)
                 if achieved else None)
    row("Cp", "window / (6 sigma)", keyed("statistical.cp", "fixed3"),
        keyed.derived(allocated and allocated["cp"], "fixed3"))
    row("Cpk", "nearest limit / (3 sigma)", keyed("statistical.cpk", "fixed3"),
        keyed.derived(allocated and allocated["cpk"], "fixed3"))
    row("Predicted yield", "normal approximation", keyed("statistical.predicted_yield", "share"),
        keyed("allocation.achieved.predicted_yield", "share"))
    if "modified_rss" in document:
        row("Modified RSS", "Drake's correction factor Cf "
            + plain(_get(document, "modified_rss.factor")),
            (keyed("modified_rss.min"), keyed("modified_rss.max")), (empty, empty), pair=True)
    return {"columns": columns, "rows": rows}


def performance_view(document: dict, keyed: _Keyed) -> dict | None:
    """Observed (Monte Carlo) against expected (exact, else the normal approximation) yield
    and ppm per side, of the simulated bands."""
    mc = document.get("monte_carlo")
    exact = document.get("exact")
    if not mc and not exact:
        return None
    bands = (mc or {}).get("bands") or (exact or {}).get("bands") or _get(document,
                                                                          "verdict.bands")
    limits = document.get("limits") or {}
    observed = None
    if mc:
        low, high = (mc.get("yield_ci95") or [None, None])[:2]
        observed = {
            "title": "Monte Carlo" + (f", {mc['samples']:,} samples"
                                      if isinstance(mc.get("samples"), int) else ""),
            "yield": keyed("monte_carlo.yield", "share"),
            "low": keyed("monte_carlo.yield_ci95.0", "share"),
            "high": keyed("monte_carlo.yield_ci95.1", "share"),
            "no_failure": mc.get("failures") == 0,
            "below": _ppm(keyed, "monte_carlo.below_lower"),
            "above": _ppm(keyed, "monte_carlo.above_upper"),
            "total": _ppm_sum(keyed, "monte_carlo.below_lower", "monte_carlo.above_upper"),
            "interval": INTERVAL_NAMES.get(mc.get("interval"), mc.get("interval") or "")}
    if exact and exact.get("yield") is not None:
        expected = {"title": "exact convolution"
                    + (" (stage 1 linearised)" if exact.get("linearised") else ""),
                    "yield": keyed("exact.yield", "share"),
                    "below": _ppm(keyed, "exact.below_lower"),
                    "above": _ppm(keyed, "exact.above_upper"),
                    "total": _ppm_sum(keyed, "exact.below_lower", "exact.above_upper")}
    else:
        expected = _normal_expected(document, keyed, bands, limits)
    return {"bands": bands, "observed": observed, "expected": expected,
            "mean": keyed("monte_carlo.mean"), "std": keyed("monte_carlo.std"),
            "samples": keyed("monte_carlo.samples", "count"),
            "seed": keyed("monte_carlo.seed", "integer")}


def _ppm(keyed: _Keyed, path: str, style: str = "ppm") -> Number:
    """A share shown in parts per million: the document's value, its text x 1e6."""
    value = _get(keyed.document, path)
    if value is None:
        return number(None)
    return Number(value, formatting.FORMATS[style](value * 1e6), keyed.prefix + path,
                  factor=1e6)


def _ppm_sum(keyed: _Keyed, *paths: str) -> Number:
    values = [_get(keyed.document, p) for p in paths]
    return keyed.derived(None if None in values else sum(values) * 1e6, "ppm")


def _normal_expected(document, keyed, bands, limits) -> dict | None:
    lower, upper = limits.get("lower"), limits.get("upper")
    if bands == ALLOCATED:
        achieved = _get(document, "allocation.achieved") or {}
        stats = normal_statistics(achieved.get("mean"), achieved.get("sigma"), lower, upper)
        predicted = keyed("allocation.achieved.predicted_yield", "share")
    else:
        statistical = document.get("statistical") or {}
        stats = normal_statistics(statistical.get("mean"), statistical.get("sigma"), lower, upper)
        predicted = keyed("statistical.predicted_yield", "share")
    if stats is None:
        return None
    below, above = stats["below"] * 1e6, stats["above"] * 1e6
    return {"title": f"normal approximation, RSS mean and sigma of the {bands} bands",
            "yield": predicted, "below": keyed.derived(below, "ppm"),
            "above": keyed.derived(above, "ppm"), "total": keyed.derived(below + above, "ppm")}


def stages_view(document: dict, keyed: _Keyed) -> dict | None:
    stages = [s for s in (document.get("nominal") or {}) if s != "total"]
    if not stages:
        return None
    mc_stages = _get(document, "monte_carlo.stages") or {}
    names = stages + ["total"]
    rows = []
    for stage in names:
        wc = f"worst_case.stages.{stage}" if stage != "total" else "worst_case"
        stage_mc = f"monte_carlo.stages.{stage}" if stage != "total" else "monte_carlo"
        text = _get(document, f"worst_case.stages.{stage}.max_text")
        maximum = keyed(f"{wc}.max")
        if text is not None:  # read back from a workbook note, at its own precision
            maximum = Number(maximum.value, text, maximum.key)
        rows.append({"stage": stage, "nominal": keyed(f"nominal.{stage}"),
                     "mean": keyed(f"mean.{stage}"), "wc_min": keyed(f"{wc}.min"),
                     "wc_max": maximum,
                     "mc_mean": keyed(f"{stage_mc}.mean"), "mc_std": keyed(f"{stage_mc}.std"),
                     "mc_min": keyed(f"{stage_mc}.min"), "mc_max": keyed(f"{stage_mc}.max")})
    return {"rows": rows, "simulated": bool(mc_stages),
            "bands": _get(document, "monte_carlo.bands")}


#: the Pareto's kind where it ranks by the total Sobol index (tolalloc.sensitivity)
SOBOL_KIND = "total Sobol index"


def pareto_view(document: dict, keyed: _Keyed) -> dict | None:
    """Rows by share, largest first: the variance share for a statistical criterion (the
    total Sobol index where the document has the ``sensitivity`` section, else the Monte Carlo
    share of the simulated bands where it has it, else the linearised share of the workbook
    bands), the worst-case share for the worst-case criterion."""
    contributors = document.get("contributors") or []
    if not contributors:
        return None
    criterion = _get(document, "allocation.criterion") or "statistical"
    mc_share = _get(document, "monte_carlo.variance_share") or {}
    index = {c.get("id"): j for j, c in enumerate(contributors)}
    if criterion == "worst-case":
        kind, bands = "worst-case share", WORKBOOK
        shares = {c["id"]: (c.get("worst_case_share"), f"contributors.{j}.worst_case_share")
                  for j, c in enumerate(contributors)}
    elif _get(document, "sensitivity.rows"):
        kind, bands = SOBOL_KIND, _get(document, "sensitivity.bands")
        shares = {r.get("id"): (r.get("total"), f"sensitivity.rows.{k}.total")
                  for k, r in enumerate(_get(document, "sensitivity.rows"))}
    elif mc_share:
        kind, bands = "variance share (Monte Carlo)", _get(document, "monte_carlo.bands")
        shares = {name: (v, f"monte_carlo.variance_share.{name}") for name, v in mc_share.items()}
    else:
        kind, bands = "variance share (linearised)", WORKBOOK
        shares = {c["id"]: (c.get("variance_share"), f"contributors.{j}.variance_share")
                  for j, c in enumerate(contributors)}
    ranked = sorted(((name, value or 0.0, key) for name, (value, key) in shares.items()),
                    key=lambda item: -item[1])
    shown, rest = ranked[:PARETO_ROWS], ranked[PARETO_ROWS:]
    rows, cumulative = [], 0.0
    suppliers = {c.get("id"): c.get("supplier") for c in contributors}
    for rank, (name, value, key) in enumerate(shown, start=1):
        cumulative += value
        j = index.get(name)
        contributor = contributors[j] if j is not None else {}
        rows.append({"rank": rank, "id": name, "stage": plain(contributor.get("stage")),
                     "supplier": suppliers.get(name),
                     "share": number(value, "percent1", keyed.prefix + key),
                     "cumulative": keyed.derived(cumulative, "percent1"),
                     "sensitivity": (keyed(f"contributors.{j}.sensitivity", "fixed3")
                                     if j is not None else number(None))})
    others = None
    if rest:
        total = sum(value for _, value, _ in rest)
        cumulative += total
        others = {"count": len(rest), "share": keyed.derived(total, "percent1"),
                  "cumulative": keyed.derived(cumulative, "percent1")}
    labels = [r["id"] for r in rows] + ([f"others ({others['count']} rows)"] if others else [])
    values = [r["share"].value for r in rows] + ([others["share"].value] if others else [])
    return {"kind": kind, "bands": bands, "criterion": criterion, "rows": rows,
            "others": others, "labels": labels, "bar_values": values,
            "with_supplier": any(r["supplier"] for r in rows),
            "with_stage": any(r["stage"] != DASH for r in rows)}


#: where a sensitivity comes from (document ``sensitivity_from``) in the report's words
SENSITIVITY_FROM = {"sheet": "sheet", "formula": "formula", "geometry": "geometry"}


def contributors_view(document: dict, keyed: _Keyed) -> dict | None:
    """The inputs, one row per contributor in the sheet's order: ID and description,
    supplier, nominal and band (as the sheet writes it and as read, in the row's unit),
    distribution, sensitivity with its source, worst-case and variance share side by side
    (of the workbook bands, linearised)."""
    contributors = document.get("contributors") or []
    if not contributors:
        return None
    rows = []
    for j, c in enumerate(contributors):
        unit, scale = _row_unit(c)
        path = f"contributors.{j}"

        def length(key, c=c, path=path, unit=unit, scale=scale):
            value = c.get(key)
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                return number(None)
            return Number(value, formatting.band(value / scale, unit),
                          f"{keyed.prefix}{path}.{key}", factor=1.0 / scale)

        source = c.get("sensitivity_from")
        rows.append({"id": c.get("id"), "description": c.get("description") or "",
                     "supplier": c.get("supplier") or "", "unit": unit,
                     "nominal": number(c.get("nominal"), "fixed",
                                       f"{keyed.prefix}{path}.nominal")
                     if c.get("nominal") else number(None),
                     "written": c.get("band_written") or "",
                     "band": (length("lower"), length("upper")),
                     "distribution": c.get("distribution") or "",
                     "sensitivity": keyed(f"{path}.sensitivity", "fixed3"),
                     "source": SENSITIVITY_FROM.get(source, c.get("sensitivity_source") or ""),
                     "worst_case_share": keyed(f"{path}.worst_case_share", "percent1"),
                     "variance_share": keyed(f"{path}.variance_share", "percent1")})
    return {"rows": rows, "with_supplier": any(r["supplier"] for r in rows),
            "with_description": any(r["description"] for r in rows),
            "with_written": any(r["written"] for r in rows),
            "with_nominal": any(r["nominal"].present for r in rows)}


_ALLOCATION_KEYS = {"id", "lower", "upper", "width", "locked", "at_limit", "kept", "old_lower",
                    "old_upper", "cost", "reason"}

#: the Monte Carlo's interval methods (tolalloc.montecarlo.INTERVALS) by their authors' names
INTERVAL_NAMES = {"clopper-pearson": "Clopper-Pearson", "wilson": "Wilson"}

#: the allocation's at_limit labels (tolalloc.allocation.AT_LIMITS) in the report's words
LIMIT_WORDS = {"min-width": "at its minimum width", "envelope-lower": "lower end at its envelope",
               "envelope-upper": "upper end at its envelope", "locked": "locked",
               "root-term": "inside the stage-1 root term", "zero-sensitivity": "zero sensitivity",
               "fixed-envelope": "fixed at its envelope"}


def allocation_view(document: dict, keyed: _Keyed) -> dict | None:
    allocation = document.get("allocation")
    if not allocation:
        return None
    status = allocation.get("status")
    optimal = status == "optimal"
    units = {c.get("id"): _row_unit(c) for c in document.get("contributors") or []}
    rows = []
    alone = {p.get("id"): k for k, p in enumerate(_get(document, "what_if.allocated_rows") or [])
             if isinstance(p, dict)}
    extra_keys: list[str] = []
    for row in allocation.get("rows") or []:
        for key, value in row.items():
            if (key not in _ALLOCATION_KEYS and key not in extra_keys
                    and isinstance(value, (int, float)) and not isinstance(value, bool)):
                extra_keys.append(key)
    for i, row in enumerate(allocation.get("rows") or []):
        unit, scale = units.get(row.get("id"), ("mm", 1.0))
        path = f"allocation.rows.{i}"

        def end(key, unit=unit, scale=scale, path=path, row=row):
            value = row.get(key)
            text = DASH if value is None else formatting.band(value / scale, unit)
            return Number(value, text, keyed.prefix + f"{path}.{key}" if value is not None
                          else None, factor=1.0 / scale)

        old_width = _width(row.get("old_lower"), row.get("old_upper"))
        new_width = _width(row.get("lower"), row.get("upper"))
        change = (new_width / old_width - 1.0) if optimal and old_width and new_width is not None \
            else None
        limit = row.get("at_limit") or ""
        at_process_limit = bool(limit) and not row.get("kept") and limit in (
            "min-width", "envelope-lower", "envelope-upper")
        changed = optimal and not (_close(row.get("lower"), row.get("old_lower"))
                                   and _close(row.get("upper"), row.get("old_upper")))
        k = alone.get(row.get("id"))
        rows.append({"id": row.get("id"), "unit": unit, "changed": changed,
                     "alone": (keyed(f"what_if.allocated_rows.{k}.yield", "share")
                               if k is not None else number(None)),
                     "old": (end("old_lower"), end("old_upper")),
                     "new": (end("lower"), end("upper")),
                     "change": keyed.derived(change, "change"),
                     "cost": keyed(f"{path}.cost", "fixed3"),
                     "limit": LIMIT_WORDS.get(limit, limit),
                     "kept": row.get("reason") if row.get("kept") else "",
                     "locked": bool(row.get("locked")), "at_process_limit": at_process_limit,
                     "extra": [keyed(f"{path}.{k}", "plain") for k in extra_keys]})
    at_limit = sum(r["at_process_limit"] for r in rows)
    return {"method": allocation.get("method"), "criterion": allocation.get("criterion"),
            "status": status, "optimal": optimal, "message": allocation.get("message"),
            "cost": keyed("allocation.cost", "fixed3"), "solver": allocation.get("solver"),
            "rows": rows, "at_limit": at_limit, "extra_keys": extra_keys,
            "ran": bool(rows), "changed": sum(r["changed"] for r in rows),
            "with_alone": any(r["alone"].present for r in rows),
            "submitted_yield": keyed("verdict.yield", "share"),
            "allocated_yield": keyed("allocated_verdict.yield", "share")}


WHAT_IF_METHODS = {"exact": "exact convolution", "monte-carlo": "Monte Carlo"}


def what_if_view(document: dict, keyed: _Keyed) -> dict | None:
    """The yield of the bands as submitted against a common scale factor on every band
    (one column per factor) and with each top contributor's band halved (document
    ``what_if``); the gain is the halved yield less the yield at 1.0x (derived)."""
    what_if = document.get("what_if")
    if not isinstance(what_if, dict) or not what_if.get("scale"):
        return None
    scale = [p for p in what_if.get("scale") or [] if isinstance(p, dict)]
    base = next((p.get("yield") for p in scale if p.get("factor") == 1.0), None)
    columns = []
    for k, p in enumerate(scale):
        path = f"what_if.scale.{k}"
        columns.append({"factor": keyed(f"{path}.factor", "plain"),
                        "yield": keyed(f"{path}.yield", "share"),
                        "ppm": _ppm_sum(keyed, f"{path}.below_lower", f"{path}.above_upper"),
                        "one": p.get("factor") == 1.0})
    halved = []
    for k, p in enumerate(what_if.get("halved") or []):
        if not isinstance(p, dict):
            continue
        path = f"what_if.halved.{k}"
        gain = p.get("yield") - base if None not in (p.get("yield"), base) else None
        halved.append({"id": p.get("id"), "yield": keyed(f"{path}.yield", "share"),
                       "gain": keyed.derived(gain, "points"),
                       "ppm": _ppm_sum(keyed, f"{path}.below_lower", f"{path}.above_upper")})
    method = WHAT_IF_METHODS.get(what_if.get("method"), plain(what_if.get("method")))
    if isinstance(what_if.get("samples"), int):
        method += f", {what_if['samples']:,} samples per point"
    # the verdict's own Monte Carlo of the same bands, which the 1x row estimates again
    judged = next((document[name] for name in ("submitted_monte_carlo", "monte_carlo")
                   if isinstance(document.get(name), dict)
                   and (document[name].get("bands") or WORKBOOK) == WORKBOOK), None)
    again = (what_if.get("method") == "monte-carlo" and judged is not None
             and judged.get("samples") != what_if.get("samples"))
    return {"scale": columns, "halved": halved, "note": what_if.get("note") or "",
            "method_text": method,
            "verdict_samples": number(judged.get("samples") if again else None, "count")}


def _close(a, b) -> bool:
    """Two band ends the same to their last bits (an unchanged row of an allocation)."""
    return a is not None and b is not None and abs(a - b) <= 1e-12 + 1e-9 * abs(b)


def _width(lower, upper):
    return None if lower is None or upper is None else upper - lower


def profile_view(document: dict, keyed: _Keyed) -> dict | None:
    profile = document.get("profile")
    if not profile:
        return None
    curve = profile.get("curve") or {}
    values = [("Equidistant modification d_rrp", keyed("profile.equidistant_modification",
                                                      "fixed6"), "mm"),
              ("Shift modification d_rp", keyed("profile.shift_modification", "fixed6"), "mm"),
              ("Modification backlash", keyed("profile.backlash"), "arcmin"),
              ("Tip / root clearance", keyed("profile.tip_root_clearance", "fixed6"), "mm"),
              ("RMS deviation from the target", keyed("profile.rms_deviation", "fixed6"), "mm")]
    return {"quantities": [v for v in values if v[1].present], "status": profile.get("status"),
            "points": profile.get("points"),
            "has_curve": bool(curve.get("phi")) and bool(curve.get("clearance")),
            "explanation": _get(profile, "paper_comparison.explanation")}


def measured_view(document: dict, keyed: _Keyed) -> dict | None:
    """The capability table of measured rows (the document's ``measured``: {"rows": [...],
    "cpk_target"} as tolalloc.measured writes it, or a plain list of rows): ID, supplier, n,
    mean and standard deviation in the row's unit (the document's are mm; to 3 significant
    digits of the standard deviation, :func:`_spread_decimals`), Cp, Cpk with its
    95 % interval, Pp, Ppk with its interval, the normality test and the law the Monte Carlo
    draws. A row is shaded when its Cpk interval's lower end is under the Cpk target."""
    measured = document.get("measured")
    base, target_key = "measured", "cpk_target"
    if isinstance(measured, dict):
        rows, base = measured.get("rows"), "measured.rows"
        target = measured.get("cpk_target")
        if target is not None:
            target_key = "measured.cpk_target"
        else:
            target = document.get("cpk_target")
    else:
        rows, target = measured, document.get("cpk_target")
    if not isinstance(rows, list) or not rows:
        return None
    units = {c.get("id"): _row_unit(c) for c in document.get("contributors") or []}
    table = []
    for i, row in enumerate(rows):
        if not isinstance(row, dict):
            continue
        path = f"{base}.{i}"
        unit, scale = units.get(row.get("id"), ("mm", 1.0))

        std = row.get("std")
        decimals = _spread_decimals(std / scale if isinstance(std, (int, float))
                                    and not isinstance(std, bool) else None, unit)

        def length(key, path=path, scale=scale, row=row, decimals=decimals):
            value = row.get(key)
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                return number(None)
            return Number(value, formatting.fixed(value / scale, decimals),
                          f"{keyed.prefix}{path}.{key}", factor=1.0 / scale)

        normality = row.get("normality")
        p_value = row.get("anderson_darling_p")
        statistic = row.get("anderson_darling_statistic")
        test = plain(normality) if normality is not None else DASH
        if isinstance(p_value, (int, float)) and not isinstance(p_value, bool):
            shown = (f"A² {statistic:.3g}, " if isinstance(statistic, (int, float))
                     and not isinstance(statistic, bool) else "")
            test += f" (AD {shown}p {p_value:.3g})"
        cells = [Number(None, plain(row.get("supplier") or ""), None),
                 keyed(f"{path}.n", "count"), length("mean"), length("std"),
                 keyed(f"{path}.cp", "fixed3"), keyed(f"{path}.cpk", "fixed3"),
                 _interval(keyed, f"{path}.cpk_ci95") if isinstance(row.get("cpk_ci95"), list)
                 else number(None),
                 keyed(f"{path}.pp", "fixed3"), keyed(f"{path}.ppk", "fixed3"),
                 _interval(keyed, f"{path}.ppk_ci95") if isinstance(row.get("ppk_ci95"), list)
                 else number(None),
                 Number(None, test, None), Number(None, plain(row.get("distribution")), None)]
        low = (row.get("cpk_ci95") or [None])[0] if isinstance(row.get("cpk_ci95"), list) \
            else None
        flagged = bool(row.get("below_cpk_target")) or (
            target is not None and low is not None and low < target)
        table.append({"id": row.get("id"), "unit": unit, "cells": cells, "flagged": flagged,
                      "warning": row.get("warning") or ""})
    return {"columns": ["Supplier", "n", "Mean", "Std", "Cp", "Cpk", "Cpk 95 %", "Pp", "Ppk",
                        "Ppk 95 %", "Normality", "Drawn from"],
            "rows": table, "warnings": [r["warning"] for r in table if r["warning"]],
            "target": number(target, "fixed3", keyed.prefix + target_key)
            if target is not None else None}


def _interval(keyed: _Keyed, path: str) -> Number:
    low, high = keyed(path + ".0", "fixed3"), keyed(path + ".1", "fixed3")
    return Number(None, f"{low.text} .. {high.text}", None)


#: the capability section's rows of parts outside the limits: document ``tails`` key, label
TAIL_ROWS = (("observed", "Observed"), ("expected_overall", "Expected overall"),
             ("expected_within", "Expected within"), ("expected_fit", "Expected, fitted law"))


def _measured_rows(document: dict) -> tuple[list, str]:
    """The measured rows and their document path (``measured.rows`` or ``measured``)."""
    measured = document.get("measured")
    if isinstance(measured, dict):
        return measured.get("rows") or [], "measured.rows"
    return (measured if isinstance(measured, list) else []), "measured"


def _spread_decimals(std, unit: str) -> int:
    """Decimals that show a spread ``std`` [unit] (and the mean beside it) to 3 significant
    digits, never
    fewer than the row's band (formatting.band: 3 for um, 4 for mm)."""
    least = 3 if unit in ("um", "\u00b5m", "\u03bcm", "micron") else 4
    if not isinstance(std, (int, float)) or isinstance(std, bool) or not std > 0:
        return least
    return min(12, max(least, 2 - math.floor(math.log10(std))))


def _p_value(keyed: _Keyed, path: str) -> Number:
    """A p-value to 3 decimals, with more for one that would round to 0 (never a silent 0)."""
    value = _get(keyed.document, path)
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return number(None)
    decimals = 3
    while decimals < 15 and value > 0 and round(value, decimals) == 0:
        decimals += 1
    return Number(value, formatting.fixed(value, decimals), keyed.prefix + path)


def _ppm_total(*parts: Number) -> Number:
    """The sum of the present ppm ``parts`` (derived), to the decimals of the finest of them
    (0.4 and 0.2 total 0.6, not 1)."""
    present = [p for p in parts if p.present]
    if not present:
        return number(None)
    total = sum(p.value * p.factor for p in present)
    decimals = max(len(p.text.split(".")[1]) if "." in p.text else 0 for p in present)
    text = formatting.ppm(total)
    if "." not in text or len(text.split(".")[1]) < decimals:
        text = f"{total:,.{decimals}f}"
    return Number(total, text, None, derived=True)


def capability_view(document: dict, keyed: _Keyed) -> list[dict]:
    """Per measured row with its values, as Minitab's Capability Sixpack shows it: the
    limits and the target (the middle of a two-sided band: the deviations are from the
    nominal, which a band need not contain), n, mean, the overall and within (moving range)
    sigma, Cp / Cpk / Pp / Ppk with their 95 % intervals, the Anderson-Darling A^2 and p, and
    the parts outside each limit in ppm, observed and expected (document ``tails``; the
    total is their sum, derived). Lengths in the row's unit (the document's are mm)."""
    rows, base = _measured_rows(document)
    units = {c.get("id"): _row_unit(c) for c in document.get("contributors") or []}
    blocks = []
    for i, row in enumerate(rows):
        if not isinstance(row, dict) or not isinstance(row.get("values"), list) \
                or not row["values"]:
            continue
        path = f"{base}.{i}"
        unit, scale = units.get(row.get("id"), ("mm", 1.0))
        details = row.get("details") if isinstance(row.get("details"), dict) else {}
        std = row.get("std")
        spread = _spread_decimals(std / scale if isinstance(std, (int, float))
                                  and not isinstance(std, bool) else None, unit)

        def length(key, decimals=None, path=path, scale=scale, unit=unit):
            value = _get(document, f"{path}.{key}")
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                return number(None)
            text = (formatting.band(value / scale, unit) if decimals is None
                    else formatting.fixed(value / scale, decimals))
            return Number(value, text, f"{keyed.prefix}{path}.{key}", factor=1.0 / scale)

        lower, upper = details.get("lower_limit"), details.get("upper_limit")
        two_sided = all(isinstance(v, (int, float)) for v in (lower, upper))
        target = None
        if two_sided:
            middle = 0.5 * (lower + upper)
            target = Number(middle, formatting.band(middle / scale, unit), None,
                            derived=True, factor=1.0 / scale)

        def index(name, path=path, row=row):
            interval = row.get(f"{name}_ci95")
            return {"name": name.capitalize(),
                    "sigma": "within" if name.startswith("c") else "overall",
                    "value": keyed(f"{path}.{name}", "fixed3"),
                    "interval": (keyed(f"{path}.{name}_ci95.0", "fixed3"),
                                 keyed(f"{path}.{name}_ci95.1", "fixed3"))
                    if isinstance(interval, list) else None}

        tails = []
        for key, label in TAIL_ROWS:
            shares = _get(row, f"tails.{key}")
            if not isinstance(shares, dict):
                continue
            where = f"{path}.tails.{key}"
            below, above = (_ppm(keyed, f"{where}.{side}") for side in ("below_lower",
                                                                          "above_upper"))
            tails.append({"label": label, "below": below, "above": above,
                          "total": _ppm_total(below, above)})
        fit = details.get("fit") if isinstance(details.get("fit"), dict) else {}
        blocks.append({
            "index": i, "id": row.get("id"), "supplier": row.get("supplier") or "",
            "unit": unit, "scale": scale, "values": row["values"],
            "sides": details.get("sides") or "two-sided",
            "lower": length("details.lower_limit"), "upper": length("details.upper_limit"),
            "target": target, "n": keyed(f"{path}.n", "count"),
            "mean": length("mean", spread), "std": length("std", spread),
            "within": length("details.sigma_within", spread),
            "indices": [index(name) for name in ("cp", "cpk", "pp", "ppk")],
            "statistic": keyed(f"{path}.anderson_darling_statistic", "fixed3"),
            "p_value": _p_value(keyed, f"{path}.anderson_darling_p"),
            "normality": row.get("normality") or "",
            "fit": {"kind": fit.get("kind") or row.get("distribution"),
                    "parameters": fit.get("parameters") if isinstance(
                        fit.get("parameters"), dict) else {},
                    "reason": fit.get("reason") or ""},
            "tails": tails, "flagged": bool(row.get("below_cpk_target")),
            "warning": row.get("warning") or ""})
    return blocks


def more_view(document: dict, keyed: _Keyed) -> list[dict]:
    """Stagger, stagger design and profile comparison blocks as label / value rows."""
    blocks = []
    stagger = document.get("stagger")
    if stagger:
        blocks.append({"title": "Staggered cycloid wheels", "message": None, "rows": [
            ("Stagger angle", keyed("stagger.angle"), "arcmin"),
            ("Yield with the stagger", keyed("stagger.yield", "share"), ""),
            ("95 % interval low", keyed("stagger.yield_ci95.0", "share"), ""),
            ("95 % interval high", keyed("stagger.yield_ci95.1", "share"), ""),
            ("Preload max", keyed("stagger.preload.max"), "arcmin"),
            ("Units preloaded", keyed("stagger.preload.fraction_preloaded", "share"), ""),
            ("Units over the preload limit",
             keyed("stagger.preload.fraction_over_max_preload", "share"), "")]})
    design = document.get("stagger_design")
    if design:
        blocks.append({"title": "Stagger design", "message": design.get("message"), "rows": [
            ("Design stagger angle", keyed("stagger_design.angle"), "arcmin"),
            ("Share of units freed of stage-2 clearance",
             keyed("stagger_design.clearance_removed", "share"), ""),
            ("Preload quantile", keyed("stagger_design.preload_quantile"), "arcmin"),
            ("Max preload allowed", keyed("stagger_design.max_preload"), "arcmin"),
            ("Over the preload limit", keyed("stagger_design.over_max_preload", "share"), "")]})
    for block in blocks:
        block["rows"] = [r for r in block["rows"] if r[1].present or r[1].text != DASH]
    return [b for b in blocks if b["rows"]]


def run_view(document: dict, prefix: str = "", explain: bool = True) -> dict:
    """Everything the run template shows, in its order; ``explain``: say the verdict's rule
    (once per page: a batch says it above the comparison)."""
    keyed = _Keyed(document, prefix)
    limits = document.get("limits") or {}
    errors = [str(e) for e in document.get("errors") or []]
    warnings = [str(w) for w in document.get("warnings") or []]
    return {
        "document": document,
        "unit": document.get("unit") or "",
        "model": document.get("model"),
        "input": _name(document.get("input")),
        "verdict": verdict_view(document, keyed),
        "submitted": submitted_view(document, keyed),
        "explain": explain,
        "lower": keyed("limits.lower"), "upper": keyed("limits.upper"),
        "has_window": limits.get("lower") is not None or limits.get("upper") is not None,
        "headline": headline_view(document, keyed),
        "performance": performance_view(document, keyed),
        "contributors": contributors_view(document, keyed),
        "what_if": what_if_view(document, keyed),
        "stages": stages_view(document, keyed),
        "pareto": pareto_view(document, keyed),
        "rare": rare_view(document, keyed),
        "sobol": sobol_view(document, keyed),
        "allocation": allocation_view(document, keyed),
        "profile": profile_view(document, keyed),
        "measured": measured_view(document, keyed),
        "capability": capability_view(document, keyed),
        "more": more_view(document, keyed),
        "errors": errors,
        "warnings": warnings,
        "assumptions": assumptions_view(document, warnings),
        "title_block": title_block_view(document),
        "seed": keyed("seed", "integer"),
        "version": _get(document, "tool.version"),
    }


RARE_SIDES = (("below", "Below the lower limit"), ("above", "Above the upper limit"))


def rare_view(document: dict, keyed: _Keyed) -> dict | None:
    """The rare-event yield (document ``rare_yield``, tolalloc.rare): the yield and its
    interval; per side the method, the failure probability in ppm with its 95 % interval,
    the samples, and at the most probable design point FORM's beta and Phi(-beta) and the
    SORM values; the design point of each side per contributor, in the row's unit and where
    it sits in the band the run judged (derived: tolalloc.rare.band_position)."""
    rare = document.get("rare_yield")
    if not isinstance(rare, dict):
        return None
    base = "rare_yield"
    sides = []
    for side, label in RARE_SIDES:
        path = f"{base}.{side}"
        data = rare.get(side) if isinstance(rare.get(side), dict) else {}
        points = [p for p in data.get("design_points") or [] if isinstance(p, dict)]
        point = f"{path}.design_points.0"
        sides.append({
            "side": side, "label": label,
            "method": method_words(data.get("method")) or DASH,
            "ppm": keyed(f"{path}.ppm", "ppm3"),
            "interval": (_ppm(keyed, f"{path}.interval.0", "ppm3"),
                         _ppm(keyed, f"{path}.interval.1", "ppm3")),
            "samples": keyed(f"{path}.samples", "count"),
            "failures": keyed(f"{path}.failures", "count"),
            "effective": keyed(f"{path}.effective_samples", "count"),
            "reached": data.get("reached"), "points": len(points),
            "beta": keyed(f"{point}.beta", "fixed3"),
            "form": _ppm(keyed, f"{point}.form", "ppm3"),
            "breitung": _ppm(keyed, f"{point}.breitung", "ppm3"),
            "hohenbichler": _ppm(keyed, f"{point}.hohenbichler", "ppm3"),
            "tvedt": _ppm(keyed, f"{point}.tvedt", "ppm3"),
            "values": (points[0].get("values") if points
                       and isinstance(points[0].get("values"), dict) else {})})
    likelier = max(sides, key=lambda s: s["ppm"].value or 0.0)
    method = method_words(rare.get("method"))
    return {"bands": rare.get("bands"), "method": method or DASH,
            "note": rare.get("note") or "",
            "yield": keyed(f"{base}.yield", "share"),
            "low": keyed(f"{base}.interval.0", "share"),
            "high": keyed(f"{base}.interval.1", "share"), "sides": sides,
            "with_form": any(s["points"] for s in sides),
            "with_effective": any(s["effective"].present for s in sides),
            "with_sorm": any(s[k].present for s in sides
                             for k in ("breitung", "hohenbichler", "tvedt")),
            "design": _design_point_rows(document, keyed, sides, rare.get("bands")),
            "design_sides": [s for s in sides if s["values"]],
            "worst": likelier["label"].lower() if likelier["values"] else None}


def _design_point_rows(document: dict, keyed: _Keyed, sides: list[dict], bands) -> list[dict]:
    """One row per contributor of the design points: per side with one, its value (keyed,
    in the row's unit) and its place in the band of the bands the run judged (derived)."""
    contributors = {c.get("id"): c for c in document.get("contributors") or []
                    if isinstance(c, dict)}
    allocated = {}
    if bands == ALLOCATED and _get(document, "allocation.status") == "optimal":
        allocated = {r.get("id"): r for r in _get(document, "allocation.rows") or []
                     if isinstance(r, dict)}
    names = []
    for side in sides:
        names += [name for name in side["values"] if name not in names]
    rows = []
    for name in names:
        contributor = contributors.get(name, {})
        unit, scale = _row_unit(contributor)
        band = allocated.get(name, contributor)
        lower, upper, nominal = band.get("lower"), band.get("upper"), contributor.get("nominal")
        cells = []
        for side in sides:
            if not side["values"]:
                continue
            value = side["values"].get(name)
            if not _is_number(value):
                cells.append((number(None), number(None)))
                continue
            shown = Number(value, formatting.band(value / scale, unit),
                           f"{keyed.prefix}rare_yield.{side['side']}.design_points.0.values."
                           f"{name}", factor=1.0 / scale)
            where = (band_position(value, nominal, lower, upper)
                     if all(_is_number(v) for v in (lower, upper, nominal)) else None)
            cells.append((shown, keyed.derived(where, "percent1")))
        rows.append({"id": name, "unit": unit, "cells": cells})
    return rows


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def sobol_view(document: dict, keyed: _Keyed) -> dict | None:
    """The Sobol indices (document ``sensitivity``, tolalloc.sensitivity) by total index,
    largest first: first order and total, each with its 95 % interval, beside the linear
    variance share; the first-order sum with its interval, the interactions' share, and
    where the indices differ from the linear shares (``differences``)."""
    section = document.get("sensitivity")
    if not isinstance(section, dict) or not section.get("rows"):
        return None
    rows = []
    for k, row in enumerate(section["rows"]):
        if not isinstance(row, dict):
            continue
        path = f"sensitivity.rows.{k}"
        rows.append({"id": row.get("id"), "order": row.get("total"),
                     "first": keyed(f"{path}.first_order", "fixed3"),
                     "first_interval": (keyed(f"{path}.first_order_interval.0", "fixed3"),
                                        keyed(f"{path}.first_order_interval.1", "fixed3")),
                     "total": keyed(f"{path}.total", "fixed3"),
                     "total_interval": (keyed(f"{path}.total_interval.0", "fixed3"),
                                        keyed(f"{path}.total_interval.1", "fixed3")),
                     "share": keyed(f"{path}.variance_share", "fixed3")})
    rows.sort(key=lambda r: -(r["order"] if _is_number(r["order"]) else -math.inf))
    confidence = section.get("confidence")
    return {"bands": section.get("bands"), "rows": rows,
            "sum": keyed("sensitivity.first_order_sum", "fixed3"),
            "sum_interval": (keyed("sensitivity.first_order_sum_interval.0", "fixed3"),
                             keyed("sensitivity.first_order_sum_interval.1", "fixed3")),
            "interactions": keyed("sensitivity.interactions", "percent1"),
            "evaluations": keyed("sensitivity.evaluations", "count"),
            "samples": keyed("sensitivity.samples", "count"),
            "confidence": (f"{confidence:.0%}".replace("%", " %") if _is_number(confidence)
                           else "95 %"),
            "how": ", ".join(plain(section.get(k)) for k in ("estimator", "design", "interval")
                             if section.get(k)),
            "differences": [str(d) for d in section.get("differences") or []]}


#: the parts of a run a batch section leaves to the input's own report: view key, name
LEFT_TO_OWN_REPORT = (("contributors", "the inputs table"), ("allocation", "the allocation"),
                      ("rare", "the rare-event yield"), ("sobol", "the Sobol indices"),
                      ("what_if", "the what-if"), ("stages", "the stages"),
                      ("profile", "the profile"), ("more", None),
                      ("capability", "each measured row's capability"),
                      ("assumptions", "the reading notes"))


def summary_view(view: dict) -> dict:
    """A run's view as one input of a batch shows it (``run_summary`` in _run.j2: about a
    page): ``elsewhere`` lists the parts it has that are left to the input's own report
    ('the inputs table, the allocation and the what-if'), and those parts are empty (None,
    the capability blocks an empty list), so that no figure is drawn for them."""
    parts = []
    for key, name in LEFT_TO_OWN_REPORT:
        if key == "more":   # its blocks by their titles ("Staggered cycloid wheels")
            parts += [f"the {block['title'][:1].lower()}{block['title'][1:]}"
                      for block in view.get("more") or []]
        elif view.get(key):
            parts.append(name)
    summary = dict(view)
    summary["elsewhere"] = (", ".join(parts[:-1]) + " and " + parts[-1] if len(parts) > 1
                            else "".join(parts))
    summary["elsewhere_many"] = len(parts) > 1
    for key, _ in LEFT_TO_OWN_REPORT:
        summary[key] = [] if key == "capability" else None   # render.py iterates over it
    return summary


#: the title block's lines: document ``title_block`` key and label
TITLE_BLOCK = (("drawing_number", "Drawing / assembly"), ("revision", "Revision"),
               ("requirement", "Requirement"), ("requirement_source", "Requirement source"),
               ("analyst", "Analyst"), ("checker", "Checker"), ("approver", "Approver"),
               ("review_date", "Date"))


def title_block_view(document: dict) -> list[tuple[str, str]]:
    """The title block's label / text pairs in their order, '' where the workbook leaves a
    line blank (a line to fill in by hand)."""
    block = document.get("title_block") if isinstance(document.get("title_block"), dict) else {}
    return [(label, str(block.get(key) or "")) for key, label in TITLE_BLOCK]


def assumptions_view(document: dict, warnings: list[str]) -> dict | None:
    """What the numbers rest on besides the sheet's values: the reader's notes (the table
    found, the columns read, units and defaults assumed, rows skipped: ``reading_notes``),
    the formula's own warnings not already among the run's, and the methods' notes (the
    exact method's, the what-if's)."""
    reading = [str(n) for n in document.get("reading_notes") or []]
    formula = [str(w) for w in _get(document, "formula.warnings") or [] if w not in warnings]
    methods = [f"{label}: {text}" for label, text in (
        ("Exact method", _get(document, "exact.note")),
        ("What-if", _get(document, "what_if.note"))) if text]
    if not (reading or formula or methods):
        return None
    return {"reading": reading, "formula": formula, "methods": methods,
            "warnings": len(warnings)}


def _name(path) -> str | None:
    from pathlib import PurePath

    return PurePath(str(path)).name if path else None


# ---------------------------------------------------------------------------------------------
# batch
# ---------------------------------------------------------------------------------------------

def batch_view(document: dict) -> dict:
    """The supplier comparison (ranked by yield, lowest first) and one section per input:
    its verdict, yield as toleranced and as measured, what drives it and who makes it; for a
    build (a supplier sheet on a base design) the files and cells its rows came from."""
    files = [f for f in document.get("files") or [] if isinstance(f, dict)]
    entries = []
    for i, item in enumerate(files):
        keyed = _Keyed(item, f"files.{i}.")
        run_document = item.get("document") if isinstance(item.get("document"), dict) else None
        verdict = item.get("verdict") or (run_document or {}).get("verdict") or {}
        status = str(verdict.get("status") or "").lower()
        name = item.get("name") or _name(item.get("path")) or f"file {i + 1}"
        interval = item.get("yield_ci95") or [None, None]
        measured = item.get("as_measured") if isinstance(item.get("as_measured"), dict) else None
        measured_verdict = str((measured or {}).get("verdict", {}).get("status") or "").lower() \
            if isinstance((measured or {}).get("verdict"), dict) else ""
        build = (run_document or {}).get("build") if run_document else None
        entry = {
            "index": i, "anchor": f"file-{i + 1}", "name": name,
            # its run's JSON document beside the batch's, whose own report has the rest
            "document_name": _name(item.get("json")) or "",
            "kind": item.get("kind") or "workbook",
            "supplier": item.get("supplier") or "", "status": item.get("status"),
            "ok": item.get("status") == "ok", "problems": list(item.get("problems") or []),
            "verdict": status or "unknown", "verdict_label": STATUS_LABELS.get(status, DASH),
            "verdict_reason": verdict.get("reason"),
            "yield": keyed("yield", "share"), "low": keyed("yield_ci95.0", "share"),
            "high": keyed("yield_ci95.1", "share"),
            "below": _ppm(keyed, "below_lower"), "above": _ppm(keyed, "above_upper"),
            "measured": measured is not None and measured.get("yield") is not None,
            "m_yield": keyed("as_measured.yield", "share"),
            "m_low": keyed("as_measured.yield_ci95.0", "share"),
            "m_high": keyed("as_measured.yield_ci95.1", "share"),
            "m_below": _ppm(keyed, "as_measured.below_lower"),
            "m_above": _ppm(keyed, "as_measured.above_upper"),
            "m_verdict": measured_verdict, "m_verdict_label": STATUS_LABELS.get(measured_verdict,
                                                                                 ""),
            "m_interval": (measured or {}).get("interval"),
            "wc_min": keyed("worst_case.min"), "wc_max": keyed("worst_case.max"),
            "rss_min": keyed("rss.min"), "rss_max": keyed("rss.max"),
            "nominal": keyed("nominal"), "unit": item.get("unit") or "",
            "samples": keyed("samples", "count"), "seed": keyed("seed", "integer"),
            "seed_from": item.get("seed_from"),
            "bands": item.get("bands"), "allocation": item.get("allocation_status"),
            "lower": keyed("limits.lower"), "upper": keyed("limits.upper"),
            "yield_value": item.get("yield"), "interval": interval,
            "m_value": (measured or {}).get("yield"),
            "m_interval_value": (measured or {}).get("yield_ci95"),
            "top": [{"id": t.get("id"), "supplier": t.get("supplier") or "",
                     "share": keyed(f"top.{k}.share", "percent1"), "kind": t.get("kind")}
                    for k, t in enumerate(item.get("top") or []) if isinstance(t, dict)],
            "cpk_rows": _cpk_rows(item, run_document),
            "build": _build_view(build) if isinstance(build, dict) else None,
            "run": (summary_view(run_view(run_document, f"files.{i}.document.",
                                          explain=False)) if run_document else None),
        }
        entries.append(entry)
    ranked = sorted(entries, key=lambda e: (e["yield_value"] is None, e["yield_value"] or 0.0))
    targets = {_get(e["run"]["document"], "verdict.yield_target") for e in entries if e["run"]}
    targets.discard(None)
    summary = document.get("summary") or {}
    units = {e["unit"] for e in entries if e["unit"]}
    batch = document.get("batch") or {}
    base = batch.get("base") if isinstance(batch.get("base"), dict) else None
    with_measured = [e for e in ranked if e["m_value"] is not None]
    target = targets.pop() if len(targets) == 1 else None
    return {"entries": entries, "ranked": ranked, "unit": units.pop() if len(units) == 1 else None,
            "with_yield": [e for e in ranked if e["yield_value"] is not None],
            "with_measured": with_measured,
            "measured": any(e["measured"] for e in entries),
            "builds": any(e["kind"] != "workbook" for e in entries),
            "base": _name(base.get("path")) if base else None,
            "target": target,
            "cpk_target": batch.get("cpk_target"),
            "files": summary.get("files", len(entries)),
            "ok": summary.get("ok", sum(e["ok"] for e in entries)),
            "failed": summary.get("failed", sum(not e["ok"] for e in entries)),
            "skipped": [s for s in document.get("skipped") or [] if isinstance(s, dict)],
            "verdicts_known": any(e["verdict"] != "unknown" for e in entries),
            "cpk_rows": [row for e in entries for row in e["cpk_rows"]],
            "version": _get(document, "tool.version")}


def _build_view(build: dict) -> dict:
    """The files a build is made of and where each row came from (document ``build``)."""
    rows = [r for r in build.get("rows") or [] if isinstance(r, dict)]
    return {"base": _name((build.get("base") or {}).get("path")),
            "files": [f for f in build.get("files") or [] if isinstance(f, dict)],
            "rows": [r for r in rows if r.get("from") != "base"],
            "kept": [r.get("id") for r in rows if r.get("from") == "base"]}


def _cpk_rows(item: dict, run_document: dict | None) -> list[dict]:
    """Rows below the Cpk target: the entry's own list (``below_cpk_target``), else the
    flagged measured rows of its document."""
    name = item.get("name") or _name(item.get("path"))
    listed = item.get("below_cpk_target")
    if isinstance(listed, list):
        return [{"file": name, "id": r.get("id"), "supplier": r.get("supplier"),
                 "cpk": formatting.fixed(r.get("cpk"), 3),
                 "low": formatting.fixed((r.get("cpk_ci95") or [None])[0]
                                         if isinstance(r.get("cpk_ci95"), list)
                                         else r.get("cpk_lower"), 3),
                 "target": plain(r.get("cpk_target"))} for r in listed if isinstance(r, dict)]
    if run_document is None:
        return []
    view = measured_view(run_document, _Keyed(run_document))
    if view is None:
        return []
    rows = run_document["measured"]["rows"] if isinstance(run_document["measured"], dict) \
        else run_document["measured"]
    return [{"file": name, "id": r.get("id"), "supplier": r.get("supplier"),
             "cpk": formatting.fixed(r.get("cpk"), 3),
             "low": formatting.fixed((r.get("cpk_ci95") or [None])[0], 3),
             "target": view["target"].text if view["target"] else DASH}
            for r, shown in zip(rows, view["rows"]) if shown["flagged"]]

