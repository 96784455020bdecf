"""A run with several outputs (tolalloc.pipeline.run_outputs): each output's numbers are those
of the single-output workbook the engineer would write for it; the joint yield and the
roll-up, worst first."""
import dataclasses
import json
import math

import pytest
from scipy.integrate import quad

from tolalloc import document as layout
from tolalloc.errors import InputError
from tolalloc.pipeline import RunOptions, run, run_outputs
from tolalloc.project import OutputSpec
from tolalloc.reader import read_workbook
from tolalloc.report import outputs_summary, outputs_to_dict
from tolalloc.verdict import judge, judge_allocated, rollup

HEADER = ["ID", "Lower", "Upper", "Nominal", "Sensitivity", "Distribution"]
#: three rows; the housing H enters both the end play and the seal gap
ROWS = [("H", -0.02, 0.02, 40.0, "normal"), ("S", -0.03, 0.0, 39.9, "normal"),
        ("L", -0.01, 0.01, 0.0, "normal")]
END_PLAY = {"H": 1.0, "S": -1.0, "L": 0.0}   # 40 - 39.9 = 0.1 nominal
SEAL_GAP = {"H": 1.0, "S": 0.0, "L": -1.0}   # the housing less the lip
WINDOWS = {"end play": (0.08, 0.14), "seal gap": (39.985, 40.03)}


def single_book(book, name, sensitivity, window, method="none"):
    lower, upper = window
    settings = [("model", "linear"), ("lower_limit", lower), ("upper_limit", upper),
                ("output_unit", "mm"), ("samples", 40_000), ("seed", 5),
                ("yield_method", "both"), ("method", method)]
    rows = [HEADER] + [[i, lo, hi, n, sensitivity[i], d] for i, lo, hi, n, d in ROWS]
    return book(f"{name}.xlsx", settings, rows)


def two_output_project(book, method="none"):
    """The end-play workbook with the seal gap added as a second output (what the Outputs
    sheet and its Sensitivity[NAME] columns will read into)."""
    project = read_workbook(single_book(book, "end play", END_PLAY, WINDOWS["end play"], method))
    specs = tuple(OutputSpec(name, *WINDOWS[name], 0.9973, "mm",
                             tuple(table[c.id] for c in project.contributors))
                  for name, table in (("end play", END_PLAY), ("seal gap", SEAL_GAP)))
    return dataclasses.replace(project, outputs=specs)


def test_each_output_is_its_own_single_output_workbook(book):
    multi = run_outputs(two_output_project(book))
    for name, table in (("end play", END_PLAY), ("seal gap", SEAL_GAP)):
        alone = run(read_workbook(single_book(book, name, table, WINDOWS[name])))
        ours = dict(multi.outputs)[name]
        assert ours.evaluation.worst_case == alone.evaluation.worst_case
        assert ours.evaluation.rss_sigma == alone.evaluation.rss_sigma
        assert ours.monte_carlo.successes == alone.monte_carlo.successes  # same seed
        assert ours.exact.yield_ == alone.exact.yield_


def test_joint_yield_and_rollup_worst_first(book):
    multi = run_outputs(two_output_project(book))
    # normal rows, sigma = width / 6: H ~ N(40, 0.04/6), S ~ N(39.885, 0.005), L ~ N(0, 0.02/6);
    # end play = H - S, seal gap = H - L. Given H = h the two are independent, so the joint
    # yield is the integral over h of phi_H(h) P(S in [h - 0.14, h - 0.08]) P(L in [h - 40.03,
    # h - 39.985]) (numerical quadrature, independent of the multivariate normal cdf)
    def normal_in(mean, sigma, lower, upper):
        return 0.5 * (math.erf((upper - mean) / (sigma * math.sqrt(2)))
                      - math.erf((lower - mean) / (sigma * math.sqrt(2))))
    s_h, s_s, s_l = 0.04 / 6, 0.005, 0.02 / 6
    (a, b), (c, d) = WINDOWS["end play"], WINDOWS["seal gap"]

    def density(h):
        return (math.exp(-0.5 * ((h - 40.0) / s_h) ** 2) / (s_h * math.sqrt(2 * math.pi))
                * normal_in(39.885, s_s, h - b, h - a) * normal_in(0.0, s_l, h - d, h - c))
    joint, _ = quad(density, 40.0 - 10 * s_h, 40.0 + 10 * s_h, epsabs=1e-12, limit=200)
    p_end = normal_in(0.115, math.hypot(s_h, s_s), a, b)
    p_seal = normal_in(40.0, math.hypot(s_h, s_l), c, d)
    assert multi.joint_exact.yield_ == pytest.approx(joint, abs=1e-6)
    assert multi.joint_exact.failures == pytest.approx({"end play": 1 - p_end,
                                                        "seal gap": 1 - p_seal}, abs=1e-12)
    low, high = multi.joint.interval
    assert low <= multi.joint_exact.yield_ <= high
    table = rollup(multi)
    # the seal gap's yield 97.8 % is below the 99.73 % target (fail), the end play's 99.86 %
    # above it (pass): the failing output first
    assert [(r["name"], r["status"]) for r in table] == [("seal gap", "fail"),
                                                          ("end play", "pass")]
    assert table[0]["joint_failure"] == multi.joint.failures["seal gap"]
    assert table[0]["yield"] == dict(multi.outputs)["seal gap"].monte_carlo.yield_  # judged

def test_joint_allocation_feeds_every_output(book):
    multi = run_outputs(two_output_project(book, method="least-cost"))
    assert multi.allocation.status == "optimal"
    bands = {r.id: (r.lower, r.upper) for r in multi.allocation.rows}
    workbook = {i: (lo, hi) for i, lo, hi, _, _ in ROWS}
    for name, single in multi.outputs:
        # each output's run is that of its workbook alone with the joint allocation as its
        # own: the workbook bands as submitted, the allocated ones beside them
        assert {c.id: (c.lower, c.upper) for c in single.stack.contributors} == workbook
        assert {c.id: (c.lower, c.upper) for c in single.allocated_stack.contributors} == bands
        assert single.allocation.rows == multi.allocation.rows
        low, high = single.allocated_evaluation.worst_case["total"]
        assert WINDOWS[name][0] - 1e-9 <= low and high <= WINDOWS[name][1] + 1e-9
        assert single.bands == "allocated"
        submitted, allocated = judge(single), judge_allocated(single)
        assert (submitted.bands, allocated.bands) == ("workbook", "allocated")
        # the submitted verdict judges the yield of the workbook bands; the allocated one
        # that of the joint bands (a Monte Carlo of each, the same seed)
        assert submitted.yield_ == single.submitted_monte_carlo.yield_
        assert allocated.yield_ == single.monte_carlo.yield_
        assert not any("joint" in w for w in single.warnings)
    assert "joint least-cost allocation" in multi.warnings[0]
    table = {r["name"]: r for r in rollup(multi)}
    for name, single in multi.outputs:
        assert (table[name]["status"], table[name]["allocated_status"]) == (
            judge(single).status, judge_allocated(single).status)
    # as submitted the seal gap's 97.8 % is below its target (test_joint_yield_and_rollup_
    # worst_first): fail, whatever the allocated bands' verdict beside it
    assert table["seal gap"]["status"] == "fail"
    assert table["seal gap"]["allocated_yield"] == dict(multi.outputs)[
        "seal gap"].monte_carlo.yield_ > dict(multi.outputs)["seal gap"].submitted_monte_carlo.yield_
    # each output's view of the joint bands: normal rows, sigma = width / 6, end play = H - S
    # and seal gap = H - L (offsets 40 - 39.9 and 40 - 0 from the nominals), its predicted
    # yield the normal Phi((U - mean) / sigma) - Phi((L - mean) / sigma)
    half = {r.id: ((r.lower + r.upper) / 2, (r.upper - r.lower) / 6) for r in multi.allocation.rows}
    for name, other, offset in (("end play", "S", 40.0 - 39.9), ("seal gap", "L", 40.0)):
        mean = offset + half["H"][0] - half[other][0]
        sigma = math.hypot(half["H"][1], half[other][1])
        lower, upper = WINDOWS[name]
        inside = 0.5 * (math.erf((upper - mean) / (sigma * math.sqrt(2)))
                        - math.erf((lower - mean) / (sigma * math.sqrt(2))))
        achieved = dict(multi.outputs)[name].allocation.achieved
        assert (achieved["mean"], achieved["sigma"]) == pytest.approx((mean, sigma), rel=1e-9)
        assert achieved["predicted_yield"] == pytest.approx(inside, abs=1e-12)
    # without an allocation the outputs' bands are the workbook's, and nothing says otherwise
    plain = run_outputs(two_output_project(book))
    assert not any("joint" in w for _, single in plain.outputs for w in single.warnings)
    assert all(r["allocated_status"] is None for r in rollup(plain))


def test_rv_outputs_need_a_stage_each(book):
    # a project built in code (the reader refuses it at each output's cell,
    # tests/test_outputs_rv.py): linear outputs handed to the rv-reducer model
    project = two_output_project(book)
    project = dataclasses.replace(project, settings=dataclasses.replace(project.settings,
                                                                        model="rv-reducer"))
    with pytest.raises(InputError) as caught:
        run_outputs(project, RunOptions(samples=1000))
    assert caught.value.problems == ["Outputs: the rv-reducer model's outputs need a Stage each; "
                                     "end play, seal gap have none"]


def test_the_document_and_summary_roll_the_outputs_up(book):
    multi = run_outputs(two_output_project(book, method="least-cost"))
    document = json.loads(json.dumps(outputs_to_dict(multi)))
    assert layout.problems(document) == []
    section = document["outputs"]
    for run_entry in section["runs"]:
        assert layout.problems(run_entry["document"]) == []
    worst = section["rollup"][0]["name"]
    # the document around the section is the worst output's own
    assert document["limits"] == next(r["document"]["limits"] for r in section["runs"]
                                      if r["name"] == worst)
    assert section["joint"]["yield"] == multi.joint.yield_
    assert section["joint"]["failures"] == multi.joint.failures
    assert section["allocation"]["status"] == "optimal"
    assert [o["name"] for o in section["allocation"]["outputs"]] == ["end play", "seal gap"]
    assert multi.warnings[0] in document["warnings"]
    text = outputs_summary(multi)
    assert text.splitlines()[0] == "2 outputs of 3 shared rows"
    assert f"fails most often: {multi.joint.worst}" in text
    assert "joint least-cost allocation" in text


def test_a_project_with_outputs_is_not_run_on_the_settings_window_alone(book):
    with pytest.raises(InputError, match="Outputs: this workbook has 2 outputs; run them with "
                                         "tolalloc.pipeline.run_outputs"):
        run(two_output_project(book))


def test_a_method_that_cannot_allocate_several_outputs_is_refused_at_its_cell(book):
    with pytest.raises(InputError, match=r"Settings!B9: several outputs are allocated by one "
                                         r"of least-cost, min-change, centering .* not "
                                         r"proportional"):
        run_outputs(two_output_project(book, method="proportional"))


def outputs_book(book, extra_rows=(), sensitivity_headers=("Sensitivity[end play]",
                                                          "Sensitivity [Seal gap]")):
    """One workbook with an Outputs sheet: each row's sensitivity to each output in its
    Sensitivity[NAME] column (blank: the row does not enter that output)."""
    settings = [("model", "linear"), ("output_unit", "mm"), ("samples", 40_000), ("seed", 5),
                ("yield_method", "both")]
    header = ["ID", "Lower", "Upper", "Nominal", "Distribution", *sensitivity_headers]
    rows = [header] + [[i, lo, hi, n, d, END_PLAY[i] or None, SEAL_GAP[i] or None]
                       for i, lo, hi, n, d in ROWS]
    outputs = [["Name", "Lower limit", "Upper limit", "Yield target", "Unit"],
               ["end play", *WINDOWS["end play"], None, None],
               ["seal gap", *WINDOWS["seal gap"], "99.73%", "mm"], *extra_rows]
    return book("outputs.xlsx", settings, rows, {"Outputs": outputs})


def test_the_outputs_sheet_reads_into_the_two_output_project(book):
    project = read_workbook(outputs_book(book))
    # end play: blank yield target and unit, the Settings' (default 0.9973, mm)
    assert [(o.name, o.lower_limit, o.upper_limit, o.yield_target, o.unit)
            for o in project.outputs] == [("end play", 0.08, 0.14, 0.9973, "mm"),
                                          ("seal gap", 39.985, 40.03, pytest.approx(0.9973),
                                           "mm")]
    assert [o.sensitivities for o in project.outputs] == [
        tuple(END_PLAY[c.id] for c in project.contributors),
        tuple(SEAL_GAP[c.id] for c in project.contributors)]
    assert ("Contributors!F1: 1 row without a value (L) does not enter 'end play'"
            in project.notes)
    # read from the one workbook, each output gives its own single-output workbook's numbers
    multi = run_outputs(project)
    for name, table in (("end play", END_PLAY), ("seal gap", SEAL_GAP)):
        alone = run(read_workbook(single_book(book, name, table, WINDOWS[name])))
        ours = dict(multi.outputs)[name]
        assert ours.evaluation.worst_case == alone.evaluation.worst_case
        assert ours.monte_carlo.successes == alone.monte_carlo.successes


def test_outputs_sheet_problems_are_listed_at_their_cells(book):
    from tolalloc.errors import WorkbookError
    with pytest.raises(WorkbookError) as caught:
        read_workbook(outputs_book(book, [["end play", 0, 1, None, None], [None, 0, 1],
                                          ["open", 1, 0], ["far", 0, 1, "150%"]]))
    problems = caught.value.problems
    assert "Outputs!A4: the output 'end play' is given twice (first at Outputs!A2); keep one row" \
        in problems
    assert "Outputs!A5: the output needs a Name; write one or clear the row" in problems
    assert ("Outputs!B6: the lower limit 1 of 'open' is above its upper limit 0; the window is "
            "[Lower limit, Upper limit]") in problems
    assert any(p.startswith("Outputs!D7: ") and p.endswith(" is not a fraction between 0 and 1; "
                                                          "write it as 0.9973 or 99.73%")
               for p in problems)
    with pytest.raises(WorkbookError, match="Outputs!A3: the output 'seal gap' has no "
                                            r"Sensitivity\[seal gap\] column on Contributors"):
        read_workbook(outputs_book(book, sensitivity_headers=("Sensitivity[end play]",
                                                              "Sensitivity[seal]")))


def test_tolalloc_run_of_an_outputs_workbook_prints_the_roll_up(book, capsys):
    from tolalloc.cli import main
    path = outputs_book(book)
    assert main(["run", str(path), "--no-output"]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0] == "2 outputs of 3 shared rows"
    assert text.index("seal gap  FAIL") < text.index("end play  PASS")  # worst first
    assert main(["run", str(path), "--no-output", "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert layout.problems(document) == []
    assert [r["name"] for r in document["outputs"]["rollup"]] == ["seal gap", "end play"]
    # the results workbook, by default beside the input (tests/test_outputs_workbook.py)
    assert main(["run", str(path)]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    assert captured.out.splitlines()[-1] == f"wrote {path.with_name('outputs.results.xlsx')}"


def _with_settings(project, **changes):
    return dataclasses.replace(project, settings=dataclasses.replace(project.settings, **changes))


def test_a_joint_yield_target_splits_over_the_outputs_in_the_statistical_allocation(book):
    from statistics import NormalDist

    target = 0.999
    project = _with_settings(two_output_project(book, method="least-cost"),
                             criterion="statistical", joint_yield_target=target)
    multi = run_outputs(project)
    assert multi.allocation.status == "optimal"
    # Bonferroni over K = 2 outputs: each held to 1 - (1 - 0.999) / 2 = 0.9995, above their
    # own 0.9973; two-sided z = Phi^-1((1 + 0.9995) / 2), and the binding output's nearer limit
    # lies z sigma from its mean (its margin of mean -+ z sigma is zero)
    z = NormalDist().inv_cdf((1 + 0.9995) / 2)
    binding = [o for o in multi.allocation.outputs if o.binds]
    assert binding
    for o in binding:
        lower, upper = WINDOWS[o.name]
        assert min(upper - o.mean, o.mean - lower) / o.sigma == pytest.approx(z, rel=1e-5)
    for o in multi.allocation.outputs:
        lower, upper = WINDOWS[o.name]
        assert min(upper - o.mean, o.mean - lower) / o.sigma >= z * (1 - 1e-6)
    # conservative: the exact joint yield of the allocated normal rows reaches the target
    assert multi.joint_exact.yield_ >= target
    assert any(w.startswith("joint_yield_target 99.9000%: the joint allocation holds end play, "
                            "seal gap to 99.9500% each (1 - (1 - 99.9000%) / 2, a Bonferroni "
                            "split") for w in multi.warnings)
    # each output's own verdict keeps its own target
    assert all(judge(single).yield_target == 0.9973 for _, single in multi.outputs)


def test_the_joint_verdict_judges_the_joint_interval_against_its_target(book):
    from tolalloc.verdict import judge_joint

    plain = run_outputs(two_output_project(book))
    assert judge_joint(plain) is None   # no joint_yield_target: no joint verdict
    assert outputs_to_dict(plain)["outputs"]["joint_verdict"] is None
    low, high = plain.joint.interval
    cases = {"pass": low - 1e-4 * (1 - low), "fail": high + (1 - high) / 2,
             "at-risk": (low + high) / 2}
    for status, target in cases.items():
        result = dataclasses.replace(plain, project=_with_settings(plain.project,
                                                                   joint_yield_target=target))
        verdict = judge_joint(result)
        assert (verdict.status, verdict.bands, verdict.yield_target) == (status, "workbook",
                                                                         target)
        assert (verdict.yield_, verdict.yield_ci95) == (plain.joint.yield_, (low, high))
        document = outputs_to_dict(result)
        assert document["outputs"]["joint_verdict"]["status"] == status
        assert f"joint       {status.upper()}: the joint Monte Carlo yield of the workbook " \
               "bands as submitted" in outputs_summary(result)
    # the seal gap fails most often (test_joint_yield_and_rollup_worst_first): the action
    # names it
    failing = judge_joint(dataclasses.replace(plain, project=_with_settings(
        plain.project, joint_yield_target=cases["fail"])))
    assert failing.actions == ("Tighten the rows that drive seal gap, the output that fails "
                               "most often in the joint run.",)


def test_joint_yield_target_is_read_warned_alone_and_refused_out_of_range(book):
    rows = [HEADER] + [[i, lo, hi, n, END_PLAY[i], d] for i, lo, hi, n, d in ROWS]
    base = [("model", "linear"), ("lower_limit", 0.08), ("upper_limit", 0.14)]
    alone = read_workbook(book("alone.xlsx", base + [("joint_yield_target", "99.9%")], rows))
    assert alone.settings.joint_yield_target == pytest.approx(0.999)
    # one output: the key has nothing to judge, and says so at its cell
    assert any(w.startswith("Settings!B5: joint_yield_target is ignored: it is the yield "
                            "several outputs (an Outputs sheet) reach together")
               for w in alone.warnings), alone.warnings
    with pytest.raises(InputError) as caught:
        read_workbook(book("bad.xlsx", base + [("joint_yield_target", "150%")], rows))
    assert "Settings!B5: '150%' is not a fraction between 0 and 1" in str(caught.value)


def test_no_output_fails_most_often_when_none_fails(book):
    # each window widened by 1 mm a side, over 100 sigma of either output (sigma < 0.01 mm):
    # no sample outside any window, so no output is named as failing most often
    project = two_output_project(book)
    wide = tuple(dataclasses.replace(spec, lower_limit=spec.lower_limit - 1.0,
                                     upper_limit=spec.upper_limit + 1.0)
                 for spec in project.outputs)
    multi = run_outputs(dataclasses.replace(project, outputs=wide))
    assert multi.joint.yield_ == 1.0 and multi.joint.worst is None
    assert "fails most often: none (no sample outside any window)" in outputs_summary(multi)
    assert outputs_to_dict(multi)["outputs"]["joint"]["worst"] is None
