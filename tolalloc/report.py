"""Plain reports of a run: the JSON document and the short human summary."""
from __future__ import annotations

import math

from . import __version__, rv
from .document import DOCUMENT_VERSION, RunDocument
from .formatting import contribution, fixed, json_safe, percent, percent_to, ppm
from .results import OutputsRunResult, RunResult
from .schema import TITLE_BLOCK_KEYS
from .verdict import judge, judge_allocated, judge_joint, rollup

#: rows of the summary's Sobol lines (the largest total indices)
SOBOL_ROWS = 5


def _sensitivity_source(result: RunResult, index: int) -> str:
    contributor = result.stack.contributors[index]
    if contributor.sensitivity is not None:
        return "user"
    if index in set(result.stack.root_rows.tolist()):
        return "model (stage-1 root term, variance-equivalent)"  # docs/model.md 6.3
    if contributor.model_id in rv.STAGE2_ERROR_KINDS and result.first_contact is not None \
            and result.first_contact.region == "two-point":
        return "model (at the binding two-point contact)"  # docs/model.md 3.3
    return "model"


def _sensitivity_from(result: RunResult, index: int) -> str:
    """Where a row's sensitivity comes from, in a reviewer's words: ``sheet`` (its
    Sensitivity or Direction column), ``formula`` (the formula's derivative at the nominal)
    or ``geometry`` (the RV model's)."""
    if result.stack.contributors[index].sensitivity is not None:
        return "sheet"
    return "formula" if result.project.settings.is_formula else "geometry"


def to_dict(result: RunResult) -> RunDocument:
    """The ``tolalloc run --json`` document (:class:`tolalloc.document.RunDocument`)."""
    evaluation = result.evaluation
    stack = result.stack
    rv_model = stack.has_stages
    stages = list(stack.stages) + (["total"] if rv_model else [])

    def by_stage(values: dict[str, float]) -> dict[str, float]:
        return {k: values[k] for k in stages} if rv_model else {"total": values["total"]}

    wc_min, wc_max = evaluation.worst_case["total"]
    contributors = []
    for j, (c, row) in enumerate(zip(stack.contributors, evaluation.rows)):
        contributors.append({
            "id": c.id,
            "description": c.description or None,
            "model_id": c.model_id,
            "stage": (int(c.stage) if rv_model else (c.stage or None)),
            "sensitivity": row.sensitivity,
            "sensitivity_source": _sensitivity_source(result, j),
            "sensitivity_from": _sensitivity_from(result, j),
            "lower": c.lower,
            "upper": c.upper,
            "nominal": c.nominal,
            "input_unit": c.unit,  # the unit the row was given in; lengths here are in mm
            "band_written": c.band_written or None,
            "supplier": c.supplier or None,
            "distribution": c.distribution,
            "mean": row.mean,
            "sigma": row.sigma,
            "cp": row.cp,
            "cpk": row.cpk,
            "mean_shift": row.shift,
            "variance_share": row.variance_share,
            "worst_case_share": row.worst_case_share,
        })
    document: RunDocument = {
        "tool": {"name": "tolalloc", "version": __version__},
        "document_version": DOCUMENT_VERSION,
        "verdict": judge(result).to_dict(),
        "allocated_verdict": _verdict_dict(judge_allocated(result)),
        "title_block": {k: result.project.settings.title_block.get(k)
                        for k in TITLE_BLOCK_KEYS},
        "input": str(result.project.path) if result.project.path else None,
        "input_sha256": result.project.input_sha256,
        "model": result.project.settings.model,
        "unit": stack.unit,
        "limits": {"lower": evaluation.lower_limit, "upper": evaluation.upper_limit},
        "nominal": by_stage(evaluation.nominal),
        "mean": by_stage(evaluation.mean),
        "at_mean_inputs": by_stage(evaluation.at_mean_inputs),
        "worst_case": {"min": wc_min, "max": wc_max,
                       "stages": {k: {"min": v[0], "max": v[1]}
                                  for k, v in evaluation.worst_case.items()} if rv_model else {}},
        "rss": {"mean": evaluation.rss_mean, "sigma": evaluation.rss_sigma,
                "min": evaluation.rss_min, "max": evaluation.rss_max, "k": evaluation.rss_k},
        "modified_rss": {"factor": evaluation.mrss_factor, "min": evaluation.mrss_min,
                         "max": evaluation.mrss_max},
        "statistical": evaluation.statistical,
        "contributors": contributors,
        "errors": list(result.errors),
        "warnings": list(result.warnings),
        "reading_notes": list(result.project.notes),
    }
    if stack.correlation is not None:  # every correlated pair, the groups' included
        rho = stack.correlation
        document["correlations"] = [
            {"ids": [stack.ids[j], stack.ids[k]], "rho": float(rho[j, k])}
            for j in range(len(rho)) for k in range(j + 1, len(rho)) if rho[j, k] != 0]
    if result.shift_sides is not None:
        document["shift_sides"] = result.shift_sides.to_dict()
    if result.first_contact is not None:
        check = result.first_contact
        document["stage2_first_contact"] = {
            "region": check.region,
            "contact_angles_deg": [math.degrees(a) for a in check.contact_angles],
            "largest_gap": check.largest_gap, "corner": check.corner,
            "linear_at_corner": check.linear_at_corner,
            "first_contact_at_corner": check.first_contact_at_corner,
            "linear_min": check.linear_min, "first_contact_min": check.first_contact_min,
            "bands": result.bands}
    if result.allocation is not None:
        allocation = result.allocation.to_dict()
        for row, full in zip(allocation["rows"], result.allocation.rows):
            row.update(old_lower=full.old_lower, old_upper=full.old_upper, cost=full.cost,
                       reason=full.reason)
        allocation.update(achieved=result.allocation.achieved, solver=result.allocation.solver)
        document["allocation"] = allocation
    if result.allocation is None:
        settings = result.project.settings
        document["allocation"] = {
            "method": settings.method, "criterion": settings.criterion, "status": "skipped",
            "cost": None, "rows": [],
            "message": "No allocation: set the Settings key 'method' to allocate tolerances."}
    stack_used = result.bands
    document["seed"] = result.seed
    if result.monte_carlo is not None:
        document["monte_carlo"] = _monte_carlo_dict(result.monte_carlo, result.seed, stack_used)
        if result.monte_carlo.stagger is not None:
            document["stagger"] = result.monte_carlo.stagger.to_dict()
    if result.exact is not None:
        document["exact"] = dict(result.exact.to_dict(), bands=stack_used)
    if stack_used == "allocated":  # the workbook's bands as submitted, same seed and streams
        submitted = result.submitted_monte_carlo
        if submitted is not None:
            document["submitted_monte_carlo"] = _monte_carlo_dict(submitted, result.seed,
                                                                  "workbook")
            if submitted.stagger is not None:
                document["submitted_monte_carlo"]["stagger"] = submitted.stagger.to_dict()
        if result.submitted_exact is not None:
            document["submitted_exact"] = dict(result.submitted_exact.to_dict(),
                                               bands="workbook")
    if result.rare_yield is not None:
        document["rare_yield"] = dict(result.rare_yield.to_dict(), bands=stack_used)
    if result.sensitivity is not None:
        document["sensitivity"] = dict(result.sensitivity.to_dict(), bands=stack_used)
    if result.what_if is not None:
        document["what_if"] = result.what_if.to_dict()
    if result.stagger_design is not None:
        document["stagger_design"] = result.stagger_design.to_dict()
    if result.formula is not None:
        compiled = result.project.formula
        document["formula"] = {"text": compiled.text, "where": compiled.where,
                               "cells": list(compiled.cells), "warnings": list(compiled.warnings)}
        document["nonlinear"] = result.formula.to_dict()
    if result.profile is not None:
        profile = result.profile.to_dict()
        profile.update(phi=result.profile.phi.tolist(), clearance=result.profile.clearance.tolist(),
                       target=result.profile.target.tolist(),
                       curve={"phi": result.profile.curve_phi.tolist(),
                              "clearance": result.profile.curve_clearance.tolist()},
                       paper_comparison=result.profile_comparison.to_dict())
        document["profile"] = profile
    if result.measured is not None:
        _add_measured(document, result.measured)
    return json_safe(document)


def outputs_to_dict(result: OutputsRunResult) -> RunDocument:
    """The run document of a workbook with an Outputs sheet: the worst output's document
    (the roll-up's first row) with the ``outputs`` section (tolalloc.document.Outputs) and
    the run's own warnings added to its own."""
    table = rollup(result)
    runs = dict(result.outputs)
    document = to_dict(runs[table[0]["name"]])
    document["warnings"] = list(document.get("warnings", [])) + list(result.warnings)
    document["outputs"] = {
        "rollup": [{k: v for k, v in row.items()} for row in table],
        "joint": result.joint.to_dict(),
        "joint_exact": None if result.joint_exact is None else result.joint_exact.to_dict(),
        "joint_verdict": _verdict_dict(judge_joint(result)),
        "joint_rare": None if result.joint_rare is None else result.joint_rare.to_dict(),
        "allocation": None if result.allocation is None else result.allocation.to_dict(),
        "warnings": list(result.warnings),
        "runs": [{"name": name, "document": to_dict(single)} for name, single in result.outputs]}
    return json_safe(document)


def outputs_summary(result: OutputsRunResult) -> str:
    """The roll-up of a run with several outputs, worst first, and the joint yield."""
    joint = result.joint
    low, high = joint.interval
    lines = [f"{len(result.outputs)} outputs of {len(result.stack.contributors)} shared rows",
             f"  joint yield {percent(joint.yield_)} ({joint.confidence:.0%} interval "
             f"{percent(low)} .. "
             f"{percent(high)}, {joint.samples} samples); fails most often: "
             f"{joint.worst or 'none (no sample outside any window)'}"]
    if result.joint_exact is not None:
        lines.append(f"  joint yield {percent(result.joint_exact.yield_)} exact (normal rows)")
    joint_verdict = judge_joint(result)
    if joint_verdict is not None:
        lines.append(f"  joint       {joint_verdict.headline}")
    bounds = result.joint_rare
    if bounds is not None:
        low, high = bounds.interval
        confidence = ("every side exact" if bounds.confidence == 1.0
                      else f">= {bounds.confidence:.0%}")
        lines.append(f"  joint failure {ppm(bounds.low)} .. {ppm(bounds.high)} from each "
                     f"output's rare-event yield (the largest .. their sum; with their "
                     f"intervals {ppm(low)} .. {ppm(high)}, {confidence}); "
                     f"the largest: {bounds.worst or 'none'}")
    if result.allocation is not None:
        lines.append(f"  allocation  {result.allocation.message}")
    width = max(len(name) for name, _ in result.outputs)
    for row in rollup(result):
        shown = "-" if row["yield"] is None else percent(row["yield"])
        verdicts = f"{row['status'].upper():<7} yield {shown:>9}"
        if row["allocated_status"] is not None:
            allocated = ("-" if row["allocated_yield"] is None
                         else percent(row["allocated_yield"]))
            verdicts = (f"as submitted {verdicts}, allocated "
                        f"{row['allocated_status'].upper():<7} yield {allocated:>9}")
        lines.append(f"  {row['name']:<{width}}  {verdicts}  "
                     f"window [{row['lower_limit']:g}, {row['upper_limit']:g}] {row['unit']}  "
                     f"outside in the joint run {percent(row['joint_failure'])}")
    lines += [f"  warning: {text}" for text in result.warnings]
    return "\n".join(lines)


def _verdict_dict(verdict) -> dict | None:
    return None if verdict is None else verdict.to_dict()


def _monte_carlo_dict(monte_carlo, seed: int | None, bands: str) -> dict:
    return dict(monte_carlo.to_dict(), seed=seed, bands=bands)


def _add_measured(document: dict, measured) -> None:
    """The measured parts of a run (tolalloc.measured.MeasuredResult): ``measured`` and
    ``as_measured``, the latter judged against the verdict's yield target."""
    document["measured"] = measured.measured_dict()
    part = measured.as_measured_dict((document.get("verdict") or {}).get("yield_target"))
    if part is not None:
        document["as_measured"] = part


def _measured_lines(result: RunResult) -> list[str]:
    """The summary's lines of the measured parts: capability per row, the as-measured yield."""
    measured = result.measured
    lines = []
    for row in measured.rows:
        c = row.capability
        interval = c.cpk_interval
        below = " BELOW the Cpk target" if row.below(measured.cpk_target) else ""
        bound = f" (95 % CI {interval.lower:.3g} .. {interval.upper:.3g})" if interval else ""
        lines.append(f"  measured    {row.id} ({row.supplier}): n {c.n}, Cpk {c.cpk:.3g}"
                     f"{bound}, Ppk {c.ppk:.3g}, drawn from {c.distribution.kind}{below}")
    am = measured.as_measured
    if am is not None:
        low, high = am.yield_ci95
        boot = (f"bootstrap of {am.replicates.size:,} replicates, ends to "
                f"{percent_to(am.step, am.step) if am.step else ''}"
                if am.replicates.size else "binomial interval")
        estimate = ("no failure in the samples" if am.monte_carlo.failures == 0 else
                    percent(am.simulated.yield_))
        lines.append(f"  as measured yield {estimate} (95 % CI {percent_to(low, am.step)} .. "
                     f"{percent_to(high, am.step)}; {boot}), {am.monte_carlo.samples:,} "
                     f"samples, seed {am.seed}")
    return lines


def _fmt(value: float, unit: str) -> str:
    return f"{value:.4g} {unit}"


def _rare_lines(rare, bands: str) -> list[str]:
    """The rare-event yield (tolalloc.rare.RareYield): method, estimate and interval, each
    side in ppm with its interval, the design point and how the method was chosen."""
    low, high = rare.interval
    lines = [f"  rare yield  {percent(rare.yield_)} (CI {percent(low)} .. {percent(high)}, "
             f"joint >= 90 % from the sides' 95 % intervals) of the {bands}, by {rare.method}"]
    sides = []
    for name, side in (("below lower", rare.below), ("above upper", rare.above)):
        a, b = side.interval
        text = (f"{name} {ppm(side.estimate)} (95 % CI {ppm(a)} .. {ppm(b)}, "
                f"{side.method}")
        if side.design_points:
            point = side.design_points[0]
            text += f", beta {point.beta:.3f}, FORM {ppm(point.form)}"
            if point.breitung is not None:
                text += f", SORM {ppm(point.breitung)}"
            if point.tvedt is not None:
                text += f" (Tvedt {ppm(point.tvedt)})"
        sides.append(text + (")" if side.reached else "; the interval target was not reached)"))
    lines.append("              " + "; ".join(sides))
    point = rare.design_point
    if point:
        side = max((rare.below, rare.above), key=lambda s: s.estimate)
        which = "below lower" if side is rare.below else "above upper"
        lines.append(f"              design point ({which}, the worst credible unit): "
                     + ", ".join(f"{k} {v:.6g}" for k, v in point.items()))
    lines.append(f"              how: {rare.note}")
    return lines


def _sensitivity_lines(indices, bands: str) -> list[str]:
    """The Sobol indices (tolalloc.sensitivity.Sensitivity), the top rows by total index,
    each with its 95 % interval and its linear variance share."""
    low, high = indices.first_order_sum_interval
    lines = [f"  sobol       of the {bands}: {indices.evaluations:,} model evaluations, "
             f"first-order sum {indices.first_order_sum:.3f} (95 % CI {low:.3f} .. {high:.3f}; "
             f"interactions {indices.interactions:.1%})"]
    for row in indices.ranked()[:SOBOL_ROWS]:
        (s_low, s_high), (t_low, t_high) = row.first_order_interval, row.total_interval
        text = (f"              {row.id}: total {row.total:.3f} ({t_low:.3f} .. {t_high:.3f}), "
                f"first order {row.first_order:.3f} ({s_low:.3f} .. {s_high:.3f})")
        if row.share is not None:
            text += f", linear share {row.share:.3f}"
        lines.append(text)
    return lines


def _yield_lines(result: RunResult, mc, exact, bands: str) -> list[str]:
    """The Monte Carlo and exact lines of one set of bands."""
    unit = result.stack.unit
    lines = []
    if mc is not None:
        low, high = mc.yield_ci95
        if mc.failures == 0:  # the point estimate is 1, the truth is only bounded below
            estimate = f"at least {percent(low)} (95 %; no failure in the samples)"
        else:
            estimate = f"{percent(mc.yield_)} (95 % CI {percent(low)} .. {percent(high)})"
        lines.append(f"  yield       {estimate}, {mc.samples:,} Monte Carlo samples of the "
                     f"{bands}, seed {result.seed}")
        lines.append(f"              below lower {percent(mc.below_lower)}, above upper "
                     f"{percent(mc.above_upper)}; mean {mc.mean:.4f}, std {mc.std:.4f} {unit}")
        if mc.stagger is not None:
            st = mc.stagger
            lines.append(f"  stagger     {st.angle:g} arcmin: yield {percent(st.yield_)}, "
                         f"preloaded {percent(st.preloaded)}, preload max "
                         f"{st.preload.max:.4f} arcmin ({bands})")
    if exact is not None:
        # within its own error estimate of 1 the convolution cannot tell 1 - 4e-16 from 1
        shown = (f"{percent(1.0)} to within its error estimate"
                 if 1.0 - exact.yield_ <= max(exact.error_estimate, 1e-12)
                 else percent(exact.yield_))
        lines.append(f"  exact       yield {shown} of the {bands} "
                     f"({'linearised stage 1, ' if exact.linearised else ''}"
                     f"convolution error estimate {exact.error_estimate:.1e})")
    return lines


def summary(result: RunResult) -> str:
    """A short human summary of a run, a few lines."""
    e = result.evaluation
    unit = result.stack.unit
    s = result.project.settings
    verdict = judge(result)
    allocated = judge_allocated(result)
    lines = [f"{result.project.path.name if result.project.path else 'project'}: {s.model}, "
             f"{len(result.stack.contributors)} contributors, window "
             f"[{e.lower_limit:g}, {e.upper_limit:g}] {unit}",
             f"  verdict     {verdict.headline}"]
    lines += [f"              next: {action}" for action in verdict.actions]
    lines += [f"              note: {note}" for note in verdict.notes]
    if allocated is not None:
        lines.append(f"  allocated   {allocated.headline}")
        lines += [f"              next: {action}" for action in allocated.actions]
        lines += [f"              note: {note}" for note in allocated.notes
                  if note not in verdict.notes]
    if result.stack.has_stages:
        parts = ", ".join(f"{k} {e.nominal[k]:.4g}" for k in result.stack.stages)
        lines.append(f"  nominal     {_fmt(e.nominal['total'], unit)}  ({parts})")
        parts = ", ".join(f"{k} {e.mean[k]:.4g}" for k in result.stack.stages)
        lines.append(f"  mean        {_fmt(e.mean['total'], unit)}  ({parts}; expected output)")
        if e.at_mean_inputs.get("total") != e.mean["total"]:
            lines.append(f"              at the mean inputs {_fmt(e.at_mean_inputs['total'], unit)} "
                         "(stage 1's root term is not linear)")
    st = e.statistical
    linearised = st.get("linearised")  # a nonlinear formula: simulated, the Taylor ones beside
    of = ", of the simulated distribution" if linearised else ""
    if not result.stack.has_stages:
        lines.append(f"  nominal     {_fmt(e.nominal['total'], unit)}")
        lines.append(f"  mean        {_fmt(e.mean['total'], unit)}{of}"
                     + (f"; linearised {linearised['mean']:.4g}" if linearised else ""))
    wc_min, wc_max = e.worst_case["total"]
    lines.append(f"  worst case  {fixed(wc_min)} .. {fixed(wc_max)} {unit}")
    lines.append(f"  RSS (3σ)    {fixed(e.rss_min)} .. {fixed(e.rss_max)} {unit}  "
                 f"(sigma {e.rss_sigma:.4g}{of}"
                 + (f"; linearised {linearised['sigma']:.4g})" if linearised else ")"))
    lines.append(f"  mod. RSS    {fixed(e.mrss_min)} .. {fixed(e.mrss_max)} {unit}  "
                 f"(Drake's Cf {e.mrss_factor:.3f})")
    basis = {"monte-carlo": "the simulated distribution: the model is not linear over the "
                            "bands; percentile Cp / Cpk, ISO 22514-2",
             "rare-event": "the simulated distribution, the yield by the rare-event estimate: "
                           "the model is not linear over the bands; percentile Cp / Cpk, "
                           "ISO 22514-2"}.get(st.get("basis"), "normal approximation")
    lines.append(f"  six sigma   Cp {st['cp']:.3g}, Cpk {st['cpk']:.3g}, predicted yield "
                 f"{percent(st['predicted_yield'])} ({basis})")
    if linearised:
        lines.append(f"              linearised (first-order, normal approximation): Cp "
                     f"{linearised['cp']:.3g}, Cpk {linearised['cpk']:.3g}, predicted yield "
                     f"{percent(linearised['predicted_yield'])}; not linear: "
                     + "; ".join(st["nonlinearity"]))
    if e.rss_min < wc_min or e.rss_max > wc_max:
        lines.append("  note: the RSS band is wider than the worst case (too few rows for the "
                     "statistical assumption); trust the worst case and Monte Carlo here")
    if wc_min < e.lower_limit and result.stack.has_stages:
        lines.append("  note: the worst case goes below the lower limit: some units may bind "
                     "(interference)")
    # the yield of the bands as submitted first, then what the allocation changes
    lines += _yield_lines(result, result.submitted_monte_carlo, result.submitted_exact,
                          "workbook bands as submitted" if result.bands == "allocated"
                          else "workbook bands")
    if result.allocation is not None:
        a = result.allocation
        lines.append(f"  allocation  {a.method}, {a.criterion}: {a.status}"
                     + (f", cost {a.cost:.4g}" if a.cost is not None else ""))
        lines.append(f"              {a.message}")
        if result.allocated_evaluation is not None:
            lo, hi = result.allocated_evaluation.worst_case["total"]
            ae = result.allocated_evaluation
            lines.append(f"              allocated bands: worst case {fixed(lo)} .. {fixed(hi)} "
                         f"{unit}, RSS (3σ) {fixed(ae.rss_min)} .. {fixed(ae.rss_max)} {unit}, "
                         f"Cpk {ae.statistical['cpk']:.3g}")
            lines += _yield_lines(result, result.monte_carlo, result.exact, "allocated bands")
    if result.rare_yield is not None:
        lines += _rare_lines(result.rare_yield, "allocated bands" if result.bands == "allocated"
                             else "workbook bands")
    if result.sensitivity is not None:
        lines += _sensitivity_lines(result.sensitivity, "allocated bands"
                                    if result.bands == "allocated" else "workbook bands")
    if result.stagger_design is not None:
        lines.append(f"  stagger design: {result.stagger_design.message}")
    if result.profile is not None:
        p = result.profile
        lines.append(f"  profile     optimum d_rrp {p.equidistant_modification:.4f} mm, d_rp "
                     f"{p.shift_modification:.4f} mm, modification backlash {p.backlash:.4g} arcmin"
                     " (the stack above uses the sheet's modification)")
        c = result.profile_comparison
        lines.append(f"              paper (4.1): d_rrp {c.paper_equidistant_modification:.3f}, d_rp "
                     f"{c.paper_shift_modification:.3f} mm, {c.paper_backlash:.4f} arcmin (paper: "
                     f"about {c.paper_reported_backlash:g}'); nearest optimum with no g4 bound at "
                     f"l = {c.closest_target:.4f} mm")
    if result.measured is not None:
        lines += _measured_lines(result)
    top = sorted(e.rows, key=lambda r: r.variance_share, reverse=True)[:3]
    # the stack's own (first-order) shares; the verdict's 'next:' names the simulated ones
    lines.append("  top contributors (variance share, first-order): " + ", ".join(
        f"{r.id} {contribution(r.variance_share)}" for r in top))
    if result.shift_sides is not None:
        sides = result.shift_sides
        lines.append(f"  shift sides {len(sides.rows)} row(s) of unknown shift direction: reported "
                     f"{sides.side(sides.reported).label} (the worse, by {sides.basis})")
    lines += [f"  ERROR: {text}" for text in result.errors]
    lines += [f"  warning: {text}" for text in result.warnings]
    return "\n".join(lines)
