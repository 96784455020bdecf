"""Several outputs of the rv-reducer model (issue 22): an Outputs sheet whose outputs are the
reducer's stages and its total, each with its own window (a Stage column); each stage run as
its own stack (tolalloc.stack.stage_stack), the total as the ordinary RV run, the joint
yield every stage and the total on the same draw of the rows."""
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import RV_GEOMETRY
from tolalloc import document as layout
from tolalloc import rv
from tolalloc.cli import main
from tolalloc.errors import WorkbookError
from tolalloc.pipeline import RunOptions, run, run_outputs
from tolalloc.reader import read_workbook

SAMPLES = Path(__file__).resolve().parent.parent / "samples"
HEADER = ["ID", "Stage", "Lower", "Upper", "Unit", "Distribution", "Sensitivity"]
#: stage 1 with two linear rows and two of its root term, stage 2 three rows (the eccentricity
#: error at kn = 0 has sensitivity -2 kn = 0), stage 3 the crank bearing and a row of the
#: user's own (20 arcmin / mm)
ROWS = [("sun_tooth_thickness", 1, -0.015, -0.005, "mm", "uniform", None),
        ("stage1_center_distance_error", 1, -0.01, 0.01, "mm", "normal", None),
        ("sun_base_pitch_error", 1, -0.004, 0.004, "mm", "uniform", None),
        ("helix_deviation", 1, 0.0, 0.006, "mm", "uniform", None),
        ("pin_radius_error", 2, -0.002, 0.0, "mm", "uniform", None),
        ("cycloid_pitch_error", 2, -0.007, 0.001, "mm", "normal", None),
        ("eccentricity_error", 2, -0.001, 0.001, "mm", "uniform", None),
        ("crank_bearing_clearance", 3, 0.0, 0.002, "mm", "uniform", None),
        ("housing", 3, -0.001, 0.001, "mm", "normal", 20.0)]
SETTINGS = [s for s in RV_GEOMETRY if s[0] not in ("lower_limit", "upper_limit")] + [
    ("kn", 0), ("samples", 200_000), ("seed", 3), ("method", "none")]
#: name -> (lower, upper [arcmin], Stage as written)
OUTPUTS = {"gears": (0.0, 0.06, 1), "mesh": (-0.1, 0.3, "Stage 2"), "bearing": (0.0, 0.2, "3"),
           "lost motion": (0.0, 0.5, "total")}
OUTPUT_HEADER = ["Name", "Lower limit", "Upper limit", "Yield target", "Unit", "Stage"]


def rv_book(book, outputs=OUTPUTS, name="rv.xlsx", settings=SETTINGS, header=OUTPUT_HEADER,
            rows=ROWS, contributors_header=HEADER):
    sheet = [header] + [[n, lo, hi, 0.9973, "arcmin", stage][:len(header)]
                        for n, (lo, hi, stage) in outputs.items()]
    return book(name, list(settings), [contributors_header] + [list(r) for r in rows],
                {"Outputs": sheet})


def geometry_model():
    """The model's own coefficients, from tolalloc.rv directly: each stage's linear
    sensitivities, stage 2's base (the modification backlash), stage 1's root weights and
    scale; the stage-3 row of the user's own has its Sensitivity."""
    geometry = rv.RVGeometry.create(**{k: v for k, v in RV_GEOMETRY if k not in (
        "model", "lower_limit", "upper_limit", "equidistant_modification", "shift_modification")})
    linear = rv.linear_sensitivities(geometry, 0.0, -0.040, -0.070)
    linear["housing"] = 20.0
    roots = rv.root_weights(geometry, {"sun_base_pitch_error", "helix_deviation"})
    return (geometry, linear, float(rv.modification_backlash(geometry, -0.040, -0.070)), roots,
            -rv.stage1_scale(geometry))


def draw(rng, m):
    """Each row's value, brute force: uniform over its band, normal about its centre with
    sigma = width / 6 (a band of +-3 sigma)."""
    values = {}
    for i, _, lo, hi, _, law, _ in ROWS:
        values[i] = (rng.uniform(lo, hi, m) if law == "uniform"
                     else rng.normal(0.5 * (lo + hi), (hi - lo) / 6.0, m))
    return values


def stages_by_hand(x):
    """Stage 1 = linear rows + root_scale sqrt(sum (c_k x_k)^2) (docs/model.md 2), stage 2 =
    its base + linear rows, stage 3 = linear rows; the total their sum."""
    _, linear, base2, roots, scale = geometry_model()
    ids = {s: [r[0] for r in ROWS if r[1] == s] for s in (1, 2, 3)}

    def lin(stage):
        return sum(linear[i] * x[i] for i in ids[stage] if i in linear)

    root = np.sqrt(sum((roots[i] * x[i]) ** 2 for i in roots))
    stages = {"gears": lin(1) + scale * root, "mesh": base2 + lin(2), "bearing": lin(3)}
    stages["lost motion"] = stages["gears"] + stages["mesh"] + stages["bearing"]
    return stages


def test_reader_takes_a_stage_per_output(book):
    project = read_workbook(rv_book(book))
    assert [(s.name, s.stage, s.unit) for s in project.outputs] == [
        ("gears", "stage1", "arcmin"), ("mesh", "stage2", "arcmin"),
        ("bearing", "stage3", "arcmin"), ("lost motion", "total", "arcmin")]
    assert "Outputs!F3: the output 'mesh' is stage 2 of the reducer alone" in project.notes
    assert ("Outputs!F5: the output 'lost motion' is the reducer's total lost motion"
            in project.notes)


def test_a_stage_output_is_that_stage_alone(book):
    multi = run_outputs(read_workbook(rv_book(book)))
    mesh = dict(multi.outputs)["mesh"]
    _, linear, base2, _, _ = geometry_model()
    stage2 = [r for r in ROWS if r[1] == 2]
    assert [c.id for c in mesh.stack.contributors] == [r[0] for r in stage2]
    # worst case of a linear stage: base + sum a centre -+ sum |a| half band
    centre = base2 + sum(linear[i] * 0.5 * (lo + hi) for i, _, lo, hi, *_ in stage2)
    spread = sum(abs(linear[i]) * 0.5 * (hi - lo) for i, _, lo, hi, *_ in stage2)
    assert mesh.evaluation.worst_case["total"] == pytest.approx((centre - spread,
                                                                centre + spread), abs=1e-12)
    # sigma: uniform w / sqrt(12), normal w / 6
    sigma = math.sqrt(sum((linear[i] * (hi - lo) / (math.sqrt(12) if law == "uniform" else 6)) ** 2
                          for i, _, lo, hi, _, law, _ in stage2))
    assert mesh.evaluation.rss_sigma == pytest.approx(sigma, rel=1e-12)
    assert mesh.evaluation.rss_mean == pytest.approx(centre, abs=1e-12)
    assert ("the output 'mesh' is stage 2 of the reducer alone: its 3 rows; the other stages' "
            "6 rows do not enter it") in mesh.warnings
    assert ("A stage output is that stage of the reducer alone, its rows only, out of the 9: "
            "'gears' (stage 1) 4, 'mesh' (stage 2) 3, 'bearing' (stage 3) 2; without the "
            "staggered assembly and the profile optimiser, which are the total's."
            ) in multi.warnings


def test_a_stage_output_with_the_root_term_against_a_brute_force_draw(book):
    multi = run_outputs(read_workbook(rv_book(book)))
    gears = dict(multi.outputs)["gears"]
    assert len(gears.stack.contributors) == 4 and gears.stack.root_rows.size == 2
    m = 2_000_000
    stage1 = stages_by_hand(draw(np.random.default_rng(11), m))["gears"]
    # the exact mean and sigma against the draw's, within 5 standard errors
    assert abs(gears.evaluation.rss_mean - stage1.mean()) < 5 * stage1.std() / math.sqrt(m)
    assert gears.evaluation.rss_sigma == pytest.approx(stage1.std(), rel=5 * math.sqrt(2 / m))
    # its Monte Carlo yield against the draw's share inside [0, 0.06]
    inside = float(np.mean((stage1 >= 0.0) & (stage1 <= 0.06)))
    n = gears.monte_carlo.samples
    se = math.sqrt(inside * (1 - inside) * (1 / n + 1 / m))
    assert 0.5 < inside < 0.999 and abs(gears.monte_carlo.yield_ - inside) < 4 * se


def test_the_total_output_is_the_plain_rv_run(book):
    multi = run_outputs(read_workbook(rv_book(book)))
    total = dict(multi.outputs)["lost motion"]
    plain = run(read_workbook(book("plain.xlsx", SETTINGS + [("lower_limit", 0.0),
                                                             ("upper_limit", 0.5)],
                                   [HEADER] + [list(r) for r in ROWS])))
    assert total.evaluation.worst_case == plain.evaluation.worst_case
    assert total.evaluation.rss_sigma == plain.evaluation.rss_sigma
    assert total.monte_carlo.successes == plain.monte_carlo.successes  # the same seed
    assert total.stack.stages == ("stage1", "stage2", "stage3")


def test_the_stage_outputs_add_up_to_the_total(book):
    multi = run_outputs(read_workbook(rv_book(book)))
    by = {name: single.evaluation for name, single in multi.outputs}
    stages = ("gears", "mesh", "bearing")
    for key in ("nominal", "mean"):
        assert sum(getattr(by[s], key)["total"] for s in stages) == pytest.approx(
            getattr(by["lost motion"], key)["total"], abs=1e-12)
    for end in (0, 1):  # the rows of a stage are in no other: the worst cases add up
        assert sum(by[s].worst_case["total"][end] for s in stages) == pytest.approx(
            by["lost motion"].worst_case["total"][end], abs=1e-12)


def test_joint_yield_against_a_brute_force_monte_carlo(book):
    multi = run_outputs(read_workbook(rv_book(book)))
    m = 2_000_000
    values = stages_by_hand(draw(np.random.default_rng(2024), m))
    inside = {n: (values[n] >= lo) & (values[n] <= hi) for n, (lo, hi, _) in OUTPUTS.items()}
    together = float(np.mean(np.logical_and.reduce(list(inside.values()))))
    joint = multi.joint
    n = joint.samples
    assert joint.method == "monte-carlo" and n == 200_000 and multi.joint_exact is None
    se = math.sqrt(together * (1 - together) * (1 / n + 1 / m))
    assert 0.3 < together < 0.99 and abs(joint.yield_ - together) < 4 * se
    low, high = joint.interval
    assert low <= together <= high
    for name, ok in inside.items():
        failure = 1.0 - float(np.mean(ok))
        assert abs(joint.failures[name] - failure) < 4 * math.sqrt(
            failure * (1 - failure) * (1 / n + 1 / m)) + 1e-12
    worst = max(inside, key=lambda k: 1.0 - float(np.mean(inside[k])))
    assert joint.worst == worst
    assert any("every stage and the total evaluated on the same draw of the rows" in w
               for w in multi.warnings)


def test_stagger_and_the_profile_optimiser_are_the_total_outputs(book):
    angle, limit = 0.03, 0.1
    settings = SETTINGS + [("stagger_angle", angle), ("max_preload", limit),
                           ("optimise_profile", "yes")]
    multi = run_outputs(read_workbook(rv_book(book, settings=settings)))
    mesh = dict(multi.outputs)["mesh"]
    assert mesh.monte_carlo.stagger is None and mesh.profile is None
    assert ("the output 'mesh' is unstaggered: stagger_angle, max_preload (the staggered "
            "assembly of the two cycloid wheels) belong to the assembled reducer, its output "
            "of Stage total") in mesh.warnings
    assert ("the output 'mesh' runs without the profile optimiser (optimise_profile): it "
            "designs the whole reducer's modification, and is run for its output of Stage "
            "total") in mesh.warnings
    total = dict(multi.outputs)["lost motion"]
    assert total.monte_carlo.stagger is not None and total.profile is not None
    assert ("stagger_angle 0.03 arcmin: the joint yield counts an output of Stage total "
            "staggered, as its own verdict does (stage 2 at max(dphi2 - 4 delta', 0), inside "
            "only with the preload within max_preload 0.1 arcmin); the stage outputs "
            "unstaggered, as their own verdicts are.") in multi.warnings
    # brute force (docs/model.md 5): dphi2' = dphi2 - 4 delta', the staggered total is the
    # other stages plus max(dphi2', 0), inside only with the preload max(-dphi2', 0) <= limit
    m = 2_000_000
    values = stages_by_hand(draw(np.random.default_rng(99), m))
    corrected = values["mesh"] - 4 * angle
    staggered = values["lost motion"] - values["mesh"] + np.maximum(corrected, 0.0)
    ok_total = (staggered >= 0.0) & (staggered <= 0.5) & (np.maximum(-corrected, 0.0) <= limit)
    inside = [ok_total] + [(values[n] >= lo) & (values[n] <= hi)
                           for n, (lo, hi, _) in OUTPUTS.items() if n != "lost motion"]
    together = float(np.mean(np.logical_and.reduce(inside)))
    failure = 1.0 - float(np.mean(ok_total))
    n = multi.joint.samples
    assert abs(multi.joint.yield_ - together) < 4 * math.sqrt(together * (1 - together)
                                                              * (1 / n + 1 / m))
    assert abs(multi.joint.failures["lost motion"] - failure) < 4 * math.sqrt(
        failure * (1 - failure) * (1 / n + 1 / m))
    # the stagger bites: the unstaggered total fails otherwise often
    plain = 1.0 - float(np.mean((values["lost motion"] >= 0) & (values["lost motion"] <= 0.5)))
    assert abs(plain - failure) > 0.05
    # and the total's own staggered Monte Carlo agrees with its share in the joint run
    own = total.monte_carlo.stagger.yield_
    assert abs(own - (1.0 - failure)) < 4 * math.sqrt(own * (1 - own) * 2 / n)


def test_problems_of_an_rv_outputs_sheet(book):
    bad = {"blank": (0.0, 0.1, None), "four": (0.0, 0.1, 4), "word": (0.0, 0.1, "planet")}
    with pytest.raises(WorkbookError) as caught:
        read_workbook(rv_book(book, bad))
    problems = caught.value.problems
    choices = ("1, 2 or 3 (a stage of the reducer alone) or total (its whole lost motion)")
    assert f"Outputs!F2: the output 'blank' needs a Stage, {choices} (got nothing)" in problems
    assert f"Outputs!F3: the output 'four' needs a Stage, {choices} (got 4)" in problems
    assert f"Outputs!F4: the output 'word' needs a Stage, {choices} (got 'planet')" in problems
    with pytest.raises(WorkbookError) as caught:
        read_workbook(rv_book(book, {"gears": (0.0, 0.1, 1)}, name="nostage.xlsx",
                              header=OUTPUT_HEADER[:5]))
    assert caught.value.problems == [
        "Outputs!A2: the output 'gears' of an rv-reducer model needs a Stage: add a Stage column "
        f"to Outputs with each output's stage, {choices}"]
    with pytest.raises(WorkbookError) as caught:
        read_workbook(rv_book(book, {"bearing": (0.0, 0.1, 3)}, name="empty.xlsx",
                              rows=[r for r in ROWS if r[1] != 3]))
    assert caught.value.problems == [
        "Outputs!F2: the output 'bearing' is stage 3, and no contributor is in stage 3: add its "
        "rows, or delete the output"]
    mm = rv_book(book, {"gears": (0.0, 0.1, 1)}, name="mm.xlsx")
    import openpyxl

    wb = openpyxl.load_workbook(mm)
    wb["Outputs"]["E2"] = "mm"
    wb.save(mm)
    with pytest.raises(WorkbookError) as caught:
        read_workbook(mm)
    assert caught.value.problems == [
        "Outputs!E2: the output 'gears' is in mm, and the rv-reducer model's outputs are in "
        "arcmin (lost motion of the output shaft): write arcmin or clear the cell"]


def test_a_stage_column_of_a_linear_workbook_is_a_problem(book):
    rows = [["ID", "Lower", "Upper", "Sensitivity[a]"], ["X", -0.1, 0.1, 1]]
    path = book("linear.xlsx", [("model", "linear"), ("output_unit", "mm")], rows,
                {"Outputs": [OUTPUT_HEADER, ["a", -1, 1, None, "mm", 2]]})
    with pytest.raises(WorkbookError) as caught:
        read_workbook(path)
    assert caught.value.problems == [
        "Outputs!F2: the Stage column is read for the rv-reducer model, and this workbook's "
        "model is linear: clear the cell, or set model to rv-reducer"]


def test_sensitivity_columns_of_rv_outputs_are_said_to_be_ignored(book):
    header = HEADER + ["Sensitivity[gears]"]
    rows = [list(r) + [1.0] for r in ROWS]
    project = read_workbook(rv_book(book, {"gears": (0.0, 0.06, 1)}, rows=rows,
                                    contributors_header=header))
    assert ("Contributors!H1: the column Sensitivity[gears] is ignored: the sensitivities of "
            "the rv-reducer output 'gears' are its stage's, from the model and the Sensitivity "
            "column; delete the column") in project.warnings


def test_the_sample_from_the_command_line(tmp_path, capsys):
    path = tmp_path / "RV-40E-121-stages.xlsx"
    shutil.copy(SAMPLES / path.name, path)
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "  output stage 1: window [0, 0.12] arcmin" in out
    assert "  output stage 2: window [-0.6, 0.7] arcmin" in out
    assert "  output lost motion: window [0, 1] arcmin" in out
    assert main(["run", str(path), "--json", "--no-output", "--samples", "20000"]) == 0
    document = json.loads(capsys.readouterr().out)
    rollup = document["outputs"]["rollup"]
    assert sorted((r["name"], r["stage"]) for r in rollup) == [
        ("lost motion", "total"), ("stage 1", "1"), ("stage 2", "2")]
    assert layout.problems(document) == []
    runs = {r["name"]: r["document"] for r in document["outputs"]["runs"]}
    assert len(runs["stage 1"]["contributors"]) == 6 and len(runs["stage 2"]["contributors"]) == 9
    assert len(runs["lost motion"]["contributors"]) == 16
    assert document["outputs"]["joint"]["samples"] == 20_000


def test_a_stage_output_keeps_its_rows_correlations(book):
    # pin_radius_error (uniform) and cycloid_pitch_error (normal) correlated 0.5 inside stage 2,
    # a cross-stage pair besides: stage 2's variance s1^2 + s2^2 + 2 rho s1 s2, s_j = a_j sigma_j
    path = rv_book(book)
    import openpyxl

    wb = openpyxl.load_workbook(path)
    sheet = wb.create_sheet("Correlation")
    for row in (["ID", "ID", "Rho"], ["pin_radius_error", "cycloid_pitch_error", 0.5],
                ["sun_tooth_thickness", "crank_bearing_clearance", 0.3]):
        sheet.append(row)
    wb.save(path)
    multi = run_outputs(read_workbook(path), RunOptions(samples=20_000))
    _, linear, _, _, _ = geometry_model()
    s1 = linear["pin_radius_error"] * 0.002 / math.sqrt(12)
    s2 = linear["cycloid_pitch_error"] * 0.008 / 6
    mesh = dict(multi.outputs)["mesh"]
    assert mesh.evaluation.rss_sigma == pytest.approx(math.sqrt(s1 ** 2 + s2 ** 2
                                                                + 2 * 0.5 * s1 * s2), rel=1e-12)
