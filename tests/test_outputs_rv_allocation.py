"""The joint allocation of the rv-reducer model's outputs (issue 22, "several outputs"): one
allocation for the windows of stage 1 (with its root term), stage 2 and the total at once;
stage 1's root-term rows fixed at their bands, their exact contribution in the constants of
the outputs that hold them (tolalloc.allocation.joint), each stage output judged on its own
rows of the allocation."""
import itertools
import json
import math
import shutil
from pathlib import Path
from statistics import NormalDist

import numpy as np
import pytest

from conftest import RV_GEOMETRY
from test_outputs_rv import geometry_model
from tolalloc.allocation import allocate, allocate_outputs
from tolalloc.cli import main
from tolalloc.pipeline import run_outputs
from tolalloc.project import shared_outputs
from tolalloc.reader import read_workbook
from tolalloc.stack import analyse, stage_stack, worst_case

SAMPLES = Path(__file__).resolve().parent.parent / "samples"
HEADER = ["ID", "Stage", "Lower", "Upper", "Unit", "Distribution", "Sensitivity",
          "Envelope lower", "Envelope upper", "Min width"]
#: stage 1: two linear rows and two of its root term (fixed: no envelope), stage 2: three
#: rows (the eccentricity error at kn = 0 has sensitivity 0), stage 3: the crank bearing and
#: a row of the user's own (20 arcmin / mm); all in mm, cost 1 / w (the defaults)
ROWS = [("sun_tooth_thickness", 1, -0.015, -0.005, "mm", "uniform", None, -0.02, 0.0, 0.002),
        ("stage1_center_distance_error", 1, -0.01, 0.01, "mm", "normal", None, -0.015, 0.015,
         0.002),
        ("sun_base_pitch_error", 1, -0.004, 0.004, "mm", "uniform", None, None, None, None),
        ("helix_deviation", 1, 0.0, 0.006, "mm", "uniform", None, None, None, None),
        ("pin_radius_error", 2, -0.002, 0.0, "mm", "uniform", None, -0.004, 0.002, 0.0005),
        ("cycloid_pitch_error", 2, -0.007, 0.001, "mm", "normal", None, -0.01, 0.004, 0.001),
        ("eccentricity_error", 2, -0.001, 0.001, "mm", "uniform", None, None, None, None),
        ("crank_bearing_clearance", 3, 0.0, 0.002, "mm", "uniform", None, 0.0, 0.004, 0.0005),
        ("housing", 3, -0.001, 0.001, "mm", "normal", 20.0, -0.002, 0.002, 0.0005)]
ROOT = ("sun_base_pitch_error", "helix_deviation")
SETTINGS = [s for s in RV_GEOMETRY if s[0] not in ("lower_limit", "upper_limit")] + [
    ("kn", 0), ("samples", 20_000), ("seed", 3), ("method", "none")]
#: stage 1 and the total bind (found by the allocation below); stage 2 has room
WINDOWS = {"gears": (0.0, 0.06, 1), "mesh": (-0.1, 0.3, 2), "lost motion": (0.0, 0.4, "total")}
STAGE = {"gears": 1, "mesh": 2, "lost motion": None}
Z = NormalDist().inv_cdf((1 + 0.9973) / 2)  # two-sided coverage of the 0.9973 yield target


def rv_book(book, windows=WINDOWS, settings=SETTINGS):
    sheet = [["Name", "Lower limit", "Upper limit", "Yield target", "Unit", "Stage"]] + [
        [n, lo, hi, 0.9973, "arcmin", stage] for n, (lo, hi, stage) in windows.items()]
    return book("rv.xlsx", list(settings), [HEADER] + [list(r) for r in ROWS],
                {"Outputs": sheet})


def shared(book, windows=WINDOWS):
    return shared_outputs(read_workbook(rv_book(book, windows)))


def by_hand(name, x):
    """An output's value for row values x (id -> value  [mm]), from tolalloc.rv's coefficients
    directly (docs/model.md 2): stage 1 = linear rows + root_scale sqrt(sum (c_k x_k)^2),
    stage 2 = its base + linear rows, stage 3 = linear rows; the total their sum."""
    _, linear, base2, roots, scale = geometry_model()
    stage = STAGE[name]
    rows = [r[0] for r in ROWS if stage is None or r[1] == stage]
    value = sum(linear.get(i, 0.0) * x[i] for i in rows)
    if stage in (None, 1):
        value = value + scale * np.sqrt(sum((roots[i] * x[i]) ** 2 for i in ROOT))
    if stage in (None, 2):
        value = value + base2
    return value


def corners(name, bands):
    """The output's exact (min, max) over the bands by enumeration: each linear row at its two
    ends, each root row at its two ends and at 0 where its band holds 0 (the root term is
    largest at a corner and smallest with each |x_k| at its smallest), brute force."""
    stage = STAGE[name]
    rows = [r[0] for r in ROWS if stage is None or r[1] == stage]
    choices = []
    for i in rows:
        lo, hi = bands[i]
        choices.append([lo, hi] + ([0.0] if i in ROOT and lo < 0 < hi else []))
    values = [by_hand(name, dict(zip(rows, point))) for point in itertools.product(*choices)]
    return min(values), max(values)


def bands_of(allocation):
    return {r.id: (r.lower, r.upper) for r in allocation.rows}


def test_worst_case_least_cost_meets_every_window_checked_by_enumeration(book):
    stack, outputs = shared(book)
    found = allocate_outputs(stack, outputs, method="least-cost", criterion="worst-case")
    assert found.status == "optimal"
    bands = bands_of(found)
    # the root rows stay at their bands, fixed with the single allocation's reason
    for r in found.rows:
        if r.id in ROOT:
            assert (r.at_limit, r.reason, r.kept) == (
                "root-term", "inside the stage-1 root term (not a linear contribution)", True)
            assert bands[r.id] == next((lo, hi) for i, _, lo, hi, *_ in ROWS if i == r.id)
    allocated = found.allocated_stack(stack)
    for o, achieved in zip(outputs, found.outputs):
        low, high = corners(o.name, bands)
        exact = worst_case(stage_stack(allocated, o.stage))["total"]
        assert exact == pytest.approx((low, high), abs=1e-12)
        assert (achieved.worst_case_min, achieved.worst_case_max) == pytest.approx((low, high),
                                                                                   abs=1e-12)
        slack = 1e-8 * (o.upper_limit - o.lower_limit)
        assert o.lower_limit - slack <= low and high <= o.upper_limit + slack
    # stage 1 binds on its upper limit, where the root term is 0 (the smallest root), and on
    # its lower limit with the root term largest: its window is met only with the root term's
    # exact range in the constants
    gears = corners("gears", bands)
    assert gears == pytest.approx(WINDOWS["gears"][:2], abs=1e-8)
    assert [o.binds for o in found.outputs] == [True, False, True]


def test_when_only_the_total_binds_the_joint_is_the_single_total_allocation(book):
    loose = {"gears": (-100.0, 100.0, 1), "mesh": (-100.0, 100.0, 2),
             "lost motion": (0.0, 0.4, "total")}
    stack, outputs = shared(book, loose)
    for criterion in ("worst-case", "statistical"):
        joint = allocate_outputs(stack, outputs, method="least-cost", criterion=criterion)
        # the single-output RV allocation of the whole stack with the total's window
        single = allocate(stack, 0.0, 0.4, method="least-cost", criterion=criterion)
        assert joint.status == single.status == "optimal"
        assert joint.cost == pytest.approx(single.cost, rel=1e-6)
        # the placement's weights G_j^2 = sum_k (a_kj / W_k)^2 hold the loose stage windows
        # at 1 / 250 of the total's width (W 200 against 0.4): equal to about 1e-5
        assert [(r.id, r.lower, r.upper) for r in joint.rows] == [
            (r.id, pytest.approx(r.lower, abs=1e-7), pytest.approx(r.upper, abs=1e-7))
            for r in single.rows]
        assert [o.binds for o in joint.outputs] == [False, False, True]


def test_statistical_least_cost_each_output_inside_by_its_exact_moments(book):
    stack, outputs = shared(book)
    found = allocate_outputs(stack, outputs, method="least-cost", criterion="statistical")
    assert found.status == "optimal"
    allocated = found.allocated_stack(stack)
    margins = []
    for o, achieved in zip(outputs, found.outputs):
        exact = analyse(stage_stack(allocated, o.stage), o.lower_limit, o.upper_limit)
        assert (achieved.mean, achieved.sigma) == pytest.approx(
            (exact.rss_mean, exact.rss_sigma), rel=1e-9)
        low, high = exact.rss_mean - Z * exact.rss_sigma, exact.rss_mean + Z * exact.rss_sigma
        slack = 1e-8 * (o.upper_limit - o.lower_limit)
        assert o.lower_limit - slack <= low and high <= o.upper_limit + slack
        margins.append(min(low - o.lower_limit, o.upper_limit - high))
    # stage 1 and the total bind: mean -+ z sigma fills their windows
    assert margins[0] == pytest.approx(0.0, abs=1e-8) and margins[2] == pytest.approx(0, abs=1e-8)
    # the exact stage-1 moments (root term included) against a brute-force draw of the
    # allocated bands: uniform rows uniform, normal ones at sigma = width / 6
    rng = np.random.default_rng(5)
    m = 400_000
    bands = bands_of(found)
    laws = {r[0]: r[5] for r in ROWS}
    x = {i: rng.uniform(lo, hi, m) if laws[i] == "uniform"
         else rng.normal(0.5 * (lo + hi), (hi - lo) / 6.0, m) for i, (lo, hi) in bands.items()}
    stage1 = by_hand("gears", x)
    assert abs(found.outputs[0].mean - stage1.mean()) < 5 * stage1.std() / math.sqrt(m)
    assert found.outputs[0].sigma == pytest.approx(stage1.std(), rel=0.01)


#: windows the workbook's bands already meet (worst case gears [-0.039, 0.070], mesh
#: [-0.276, 0.436], total [-0.336, 0.717] arcmin): centering has room to place
ROOMY = {"gears": (-0.05, 0.1, 1), "mesh": (-0.3, 0.5, 2), "lost motion": (-0.4, 0.8, "total")}


def output_range(name, allocated, criterion, bands):
    """The criterion's range of one output on the allocated bands, found independently: the
    corner enumeration (worst case) or the stage stack's exact mean -+ z sigma."""
    if criterion == "worst-case":
        return corners(name, bands)
    stage = {1: "stage1", 2: "stage2", None: "total"}[STAGE[name]]
    exact = analyse(stage_stack(allocated, stage), -math.inf, math.inf)
    return exact.rss_mean - Z * exact.rss_sigma, exact.rss_mean + Z * exact.rss_sigma


@pytest.mark.parametrize("method, windows", [("min-change", WINDOWS), ("centering", ROOMY)])
@pytest.mark.parametrize("criterion", ["worst-case", "statistical"])
def test_min_change_and_centering_meet_every_window(book, method, windows, criterion):
    stack, outputs = shared(book, windows)
    found = allocate_outputs(stack, outputs, method=method, criterion=criterion)
    assert found.status == "optimal"
    bands = bands_of(found)
    allocated = found.allocated_stack(stack)
    relative = []
    for o in outputs:
        low, high = output_range(o.name, allocated, criterion, bands)
        size = o.upper_limit - o.lower_limit
        assert o.lower_limit - 1e-8 * size <= low and high <= o.upper_limit + 1e-8 * size
        relative.append(min(low - o.lower_limit, o.upper_limit - high) / size)
    if method == "centering":
        # the widths kept; the binding outputs are those of the smallest relative margin
        assert [r.width for r in found.rows] == pytest.approx(
            [hi - lo for _, _, lo, hi, *_ in ROWS], abs=1e-12)
        assert [o.binds for o in found.outputs] == [
            r <= min(relative) + 1e-6 for r in relative]
        assert min(relative) > 0.05  # the room the windows leave, shared out
    else:  # stage 1 and the total bind, as for least cost
        assert found.outputs[0].binds and found.outputs[2].binds


def test_infeasible_windows_name_the_binding_output(book):
    tight = {"gears": (0.0, 0.01, 1), "mesh": (-1.0, 1.0, 2), "lost motion": (-1.0, 1.0, "total")}
    stack, outputs = shared(book, tight)
    found = allocate_outputs(stack, outputs, method="least-cost", criterion="worst-case")
    assert found.status == "infeasible" and found.cost is None
    assert [o.binds for o in found.outputs] == [True, False, False]
    # stage 1's narrowest worst-case span: the root term's fixed span |root_scale| sqrt(sum
    # (c_k max|x_k|)^2) (its smallest is 0, both bands hold 0) plus its linear rows at their
    # min widths, sum |a_j| min width_j
    _, linear, _, roots, scale = geometry_model()
    span = (abs(scale) * math.hypot(roots["sun_base_pitch_error"] * 0.004,
                                    roots["helix_deviation"] * 0.006)
            + abs(linear["sun_tooth_thickness"]) * 0.002
            + abs(linear["stage1_center_distance_error"]) * 0.002)
    short = (span - 0.01) / 2  # centred at best: that much outside on each side
    assert found.message.startswith(
        "Infeasible: with every free row at its minimum width the windows cannot all be met "
        "at once; the placement that keeps the smallest margin largest gives gears [0, 0.01] "
        f"arcmin: at best lower margin {-short:.6g}, upper margin {-short:.6g} arcmin (binds); "
        "alone: Infeasible: with every free row at its minimum width the process limits "
        f"allow at best a worst-case output of [{-short:.6g}, {0.01 + short:.6g}] arcmin "
        f"(width {span:.6g}), which does not fit the window [0, 0.01] arcmin (width 0.01).")
    assert "Binding rows: helix_deviation (root-term, " in found.message
    assert "; mesh [-1, 1] arcmin: at best lower margin " in found.message


def test_each_stage_run_judges_its_own_rows_of_the_joint_allocation(book):
    settings = [s for s in SETTINGS if s[0] != "method"] + [
        ("method", "least-cost"), ("stagger_angle", 0.1)]
    project = read_workbook(rv_book(book, settings=settings))
    multi = run_outputs(project)
    joint = bands_of(multi.allocation)
    runs = dict(multi.outputs)
    for name, stage in (("gears", 1), ("mesh", 2)):
        own = [r[0] for r in ROWS if r[1] == stage]
        run = runs[name]
        assert [r.id for r in run.allocation.rows] == own
        assert [(c.id, c.lower, c.upper) for c in run.allocated_stack.contributors] == [
            (i, *joint[i]) for i in own]
    assert [c.id for c in runs["lost motion"].allocated_stack.contributors] == [r[0] for r in ROWS]
    assert ("The joint allocation is of the unstaggered stages and total, as the allocation of "
            "one output is: stagger_angle and max_preload are not in it; the total's own verdict "
            "and the joint Monte Carlo count the allocated bands staggered."
            ) in multi.warnings


def test_the_sample_allocated_from_the_command_line(tmp_path, capsys):
    path = tmp_path / "RV-40E-121-stages.xlsx"
    shutil.copy(SAMPLES / path.name, path)
    assert main(["run", str(path), "--set", "method=least-cost", "--samples", "20000",
                 "--seed", "1", "--no-output", "--json"]) == 0
    found = json.loads(capsys.readouterr().out)["outputs"]
    assert found["allocation"]["status"] == "optimal"
    assert [(r["name"], r["status"], r["allocated_status"]) for r in found["rollup"]] == [
        ("stage 1", "fail", "pass"), ("stage 2", "fail", "pass"),
        ("lost motion", "fail", "pass")]
    # the sample's three root-term rows (tolalloc.rv.RV_CONTRIBUTORS, term 'root') kept
    assert [r["id"] for r in found["allocation"]["rows"] if r["at_limit"] == "root-term"] == [
        "sun_base_pitch_error", "planet_base_pitch_error", "helix_deviation"]
