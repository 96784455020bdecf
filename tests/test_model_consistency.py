"""End to end: the numbers a run reports are what their names say.

Expected values come from closed forms written out here, hand computation, the figures of
docs/model.md, or a large Monte Carlo of the tool's own simulator; never from the code
under test.
"""
from __future__ import annotations

import dataclasses
import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import RV_GEOMETRY
from tolalloc import rv
from tolalloc.cli import main
from tolalloc.exact import exact_yield
from tolalloc.pipeline import RunOptions, run, worse_side
from tolalloc.results import SideResult
from tolalloc.project import Project, Settings
from tolalloc.stack import Contributor, analyse

ARCMIN = 10800.0 / math.pi
K1 = 0.8125
S = math.sqrt(1.0 - K1 ** 2)
# stage1_scale = ARCMIN / (cos 20deg * r1 * i) with r1 = 9, i = 121 (docs/model.md 2)
STAGE1_SCALE = ARCMIN / (math.cos(math.radians(20.0)) * 9.0 * 121.0)
GEOMETRY = dict(pin_circle_radius=64, pin_radius=3, eccentricity=1.3, cycloid_teeth=39,
                sun_teeth=12, planet_teeth=36, module=1.5)


def run_json(capsys, path, *extra) -> dict:
    assert main(["run", str(path), "--json", "--no-output", *extra]) == 0
    return json.loads(capsys.readouterr().out)


def rv_settings(pairs):
    """The paper's Settings rows with ``pairs`` (key, value) replacing or adding keys."""
    return [row for row in RV_GEOMETRY if row[0] not in dict(pairs)] + list(pairs)


# ---------------------------------------------------------------- item 1: mean = expected output
def test_one_root_row_mean_is_the_expected_output(capsys, book):
    # docs/model.md 6.2: sun_base_pitch_error -5..5 um uniform on RV-40E: E|x| = a/2 = 2.5e-3 mm, so
    # E[stage 1] = -stage1_scale * 2.5e-3 = -0.008398' (the root at the mean inputs is 0)
    path = book(settings=rv_settings([("samples", 400_000), ("seed", 7)]),
                contributors=[["ID", "Lower", "Upper", "Unit"], ["sun_base_pitch_error", -5, 5, "um"]])
    doc = run_json(capsys, path)
    expected = -STAGE1_SCALE * 2.5e-3
    assert expected == pytest.approx(-0.008398, abs=5e-7)
    assert doc["mean"]["stage1"] == pytest.approx(expected, rel=1e-12)
    assert doc["at_mean_inputs"]["stage1"] == 0.0
    nominal = doc["nominal"]["total"]  # the modification backlash, 0.1095'
    assert doc["mean"]["total"] == pytest.approx(nominal + expected, rel=1e-12)
    assert doc["rss"]["mean"] == doc["mean"]["total"] == doc["statistical"]["mean"]
    # sigma: Var|x| = a^2/3 - a^2/4 = a^2/12 (uniform on [-a, a])
    assert doc["rss"]["sigma"] == pytest.approx(STAGE1_SCALE * 0.005 / math.sqrt(12), rel=1e-12)
    # the tool's own Monte Carlo (issue: -0.008397') within its standard error
    mc = doc["monte_carlo"]
    assert abs(mc["mean"] - doc["mean"]["total"]) < 4.5 * mc["std"] / math.sqrt(mc["samples"])
    # and the exact method is centred on the same mean
    assert doc["rss"]["mean"] == pytest.approx(mc["mean"], abs=5 * mc["std"] / math.sqrt(mc["samples"]))


def test_exact_method_is_centred_on_the_expected_output():
    geometry = rv.RVGeometry.create(**GEOMETRY)
    project = Project(Settings("rv-reducer", 1.0, 0.0, "arcmin", geometry=GEOMETRY,
                               equidistant_modification=-0.04, shift_modification=-0.07,
                               yield_method="exact"),
                      (Contributor("sun_base_pitch_error", -0.005, 0.005,
                                   model_id="sun_base_pitch_error", stage="1"),))
    result = run(project)
    base = float(rv.modification_backlash(geometry, -0.04, -0.07))
    assert result.exact.mean == pytest.approx(base - STAGE1_SCALE * 0.0025, rel=1e-12)
    assert result.exact.std == pytest.approx(STAGE1_SCALE * 0.005 / math.sqrt(12), rel=1e-12)


# ---------------------------------------------------------------- item 2: contact-point sensitivities
def test_sensitivities_in_the_json_are_those_of_the_binding_contact(capsys, book):
    # docs/model.md 3.3 at (0.02, 0.015) mm: equidistant_modification_error 166.58 arcmin/mm,
    # shift_modification_error -124.937 (by hand: -2 K1 D/sqrt(E^2 - D^2) ARCMIN/(e Zc))
    path = book(settings=rv_settings([("equidistant_modification", 0.02),
                                      ("shift_modification", 0.015), ("samples", 1000),
                                      ("upper_limit", 3.0)]),
                contributors=[["ID", "Lower", "Upper", "Unit"],
                              ["equidistant_modification_error", -2, 0, "um"],
                              ["shift_modification_error", 0, 2, "um"],
                              ["eccentricity_error", -1, 1, "um"]])
    doc = run_json(capsys, path)
    rows = {row["id"]: row for row in doc["contributors"]}
    assert rows["equidistant_modification_error"]["sensitivity"] == pytest.approx(166.58, abs=5e-3)
    assert rows["shift_modification_error"]["sensitivity"] == pytest.approx(
        -2 * K1 * 0.015 / math.sqrt(0.02 ** 2 - 0.015 ** 2) * ARCMIN / 50.7, rel=1e-12)
    assert "two-point" in rows["shift_modification_error"]["sensitivity_source"]
    contact = doc["stage2_first_contact"]
    assert contact["region"] == "two-point"
    assert [round(a, 2) for a in contact["contact_angles_deg"]] == [13.09, 84.09]
    # the eccentricity error lowers stage 2 by 2 |Kn*| |de| ARCMIN/(e Zc) whatever its sign:
    # |Kn*| = sqrt(D^2 - s^2 E^2)/sqrt(E^2 - D^2) = 0.71345, so up to 0.0967' at |de| = 1 um,
    # more than 1 % of the window (3'): a warning with the number
    kink = math.sqrt(0.015 ** 2 - S * S * 0.02 ** 2) / math.sqrt(0.02 ** 2 - 0.015 ** 2)
    assert contact["largest_gap"] >= 2 * kink * 0.001 * ARCMIN / 50.7 - 1e-9
    text = " ".join(doc["warnings"])
    assert "13.09 and 84.09 deg" in text and "overstates stage 2 by up to" in text


def test_nominal_interference_is_an_error_of_the_design(capsys, book):
    # -0.04/-0.04: 2 (d_rrp - s d_rp)/(e Zc) ARCMIN = 2 (-0.04 + 0.582961*0.04)/50.7 * 3437.75
    # = 2 * (-0.0166816)/50.7 * 3437.75 = -2.2622' (docs/model.md 3.1)
    path = book(settings=rv_settings([("shift_modification", -0.04), ("samples", 1000)]),
                contributors=[["ID", "Lower", "Upper", "Unit"], ["pin_radius_error", -2, 0, "um"]])
    doc = run_json(capsys, path)
    expected = 2 * (-0.04 + S * 0.04) / 50.7 * ARCMIN
    assert doc["nominal"]["stage2"] == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(-2.2622, abs=5e-5)
    errors = doc["errors"]  # the level is the list: no text prefix
    assert len(errors) == 1
    assert errors[0].startswith("the nominal design interferes") and "-0.04 mm" in errors[0]
    assert "Settings!B" in errors[0] and "-2.2622 arcmin" in errors[0]
    assert not [w for w in doc["warnings"] if "interferes" in w]
    out_path = path.with_name("out.xlsx")
    assert main(["run", str(path), "-o", str(out_path)]) == 0
    captured = capsys.readouterr()
    assert "  ERROR: the nominal design interferes" in captured.out
    assert f"tolalloc: error: {errors[0]}" in captured.err
    # the results workbook keeps the level ("Error: " note) and the report reads it back
    from tolalloc.htmlreport.readback import load

    again = load(out_path).document
    assert again["errors"] == errors
    assert not [w for w in again["warnings"] if "interferes" in w]


def test_the_paper_design_has_no_stage2_warning(capsys, tmp_path):
    # the sample (-0.040, -0.070 mm, Table 1 bands) stays at phi0: the linear model is
    # within 0.001' of the first contact over the bands, far below 1 % of the window
    import shutil
    from pathlib import Path

    sample = Path(__file__).resolve().parents[1] / "samples" / "RV-40E-121.xlsx"
    copy = tmp_path / sample.name
    shutil.copy(sample, copy)
    doc = run_json(capsys, copy, "--samples", "2000")
    assert doc["stage2_first_contact"]["region"] == "phi0"
    assert doc["stage2_first_contact"]["largest_gap"] < 0.01
    assert not [w for w in doc["warnings"] if w.startswith("stage 2")] and doc["errors"] == []
    assert doc["mean"]["stage1"] == pytest.approx(0.038459, abs=5e-7)  # docs/model.md 6.2


# ---------------------------------------------------------------- item 4: unknown shift direction
def chain_project(cp=1.33, cpk=1.0, direction=None, method="none", yield_method="exact"):
    # gap = A - B - C (hand values in tests/test_stack.py::test_cpk_both_ways_by_hand)
    rows = (Contributor("A", -0.1, 0.1, nominal=50.0, sensitivity=1.0, distribution="normal",
                        cp=cp, cpk=cpk, shift_direction=direction, envelope_lower=-0.3,
                        envelope_upper=0.3),
            Contributor("B", -0.05, 0.05, nominal=30.0, sensitivity=-1.0, distribution="normal",
                        envelope_lower=-0.3, envelope_upper=0.3),
            Contributor("C", -0.05, 0.05, nominal=19.8, sensitivity=-1.0, envelope_lower=-0.3,
                        envelope_upper=0.3))
    return Project(Settings("linear", 0.45, 0.05, "mm", method=method, criterion="statistical",
                            yield_method=yield_method, samples=50_000, seed=3), rows)


def test_unknown_shift_is_evaluated_both_ways_and_the_worse_reported():
    # by hand: Cpk 1.39723 with the shift up (toward higher output), 1.00060 down; the window
    # centre 0.25 lies above the centred mean 0.2, so down is worse
    result = run(chain_project(yield_method="both"))
    sides = result.shift_sides
    assert sides is not None and sides.rows == ("A",)
    assert sides.reported == -1.0 and result.stack.shift_side == -1.0
    assert result.evaluation.statistical["cpk"] == pytest.approx(1.00060, abs=5e-6)
    assert sides.side(1.0).evaluation.statistical["cpk"] == pytest.approx(1.39723, abs=5e-6)
    # the reported Monte Carlo and exact results are the down side's
    assert result.exact is sides.side(-1.0).exact and result.monte_carlo is sides.side(-1.0).monte_carlo
    assert result.exact.yield_ < sides.side(1.0).exact.yield_
    assert any("both directions were evaluated" in w and "toward lower output" in w
               for w in result.warnings)
    from tolalloc.report import to_dict

    document = to_dict(result)["shift_sides"]
    assert document["reported"] == -1.0 and document["rows"] == ["A"]
    assert [s["side"] for s in document["sides"]] == [1.0, -1.0]
    assert {"cpk", "predicted_yield", "exact_yield", "monte_carlo_yield"} <= set(document["sides"][0])


def test_a_given_shift_direction_is_used_as_given():
    up = run(chain_project(direction=1.0))
    assert up.shift_sides is None
    assert up.evaluation.statistical["cpk"] == pytest.approx(1.39723, abs=5e-6)
    down = run(chain_project(direction=-1.0))
    assert down.evaluation.statistical["cpk"] == pytest.approx(1.00060, abs=5e-6)


def test_worse_side_uses_the_first_measure_that_differs():
    evaluation = analyse(_stack(), 0.05, 0.45)
    other = dataclasses.replace(evaluation, statistical=dict(evaluation.statistical, cpk=0.5))
    sides = [SideResult(1.0, evaluation), SideResult(-1.0, other)]
    assert worse_side(sides)[0].side == -1.0 and worse_side(sides)[1] == "cpk"
    same = [SideResult(1.0, evaluation), SideResult(-1.0, evaluation)]
    assert worse_side(same) == (same[0], "tie")


def _stack():
    from tolalloc.project import build_stack

    return build_stack(chain_project())


def test_allocation_on_the_down_side_is_consistent():
    # the allocation is made on the statistically worse side (down here); its own model of
    # the free rows' means must use that side's directions, or its numpy verification fails
    result = run(chain_project(method="least-cost"))
    assert result.allocation.status == "optimal"
    assert result.shift_sides.allocation_side == -1.0
    achieved = result.allocation.achieved["mean"]
    # the allocated bands on the side they were allocated on (the run may report the other
    # side afterwards, with a warning: the allocation moved the mean)
    on_side = result.shift_sides.side(-1.0).evaluation
    assert achieved == pytest.approx(on_side.rss_mean, rel=1e-9)


@st.composite
def chains(draw):
    rows = []
    for j in range(draw(st.integers(1, 4))):
        width = draw(st.floats(0.01, 0.2))
        centre = draw(st.floats(-0.05, 0.05))
        shifted = draw(st.booleans()) or j == 0
        cp = draw(st.floats(1.0, 2.0))
        rows.append(Contributor(f"r{j}", centre - width / 2, centre + width / 2,
                                sensitivity=draw(st.sampled_from([-2.0, -1.0, 0.5, 1.0, 3.0])),
                                distribution="normal", cp=cp,
                                cpk=draw(st.floats(0.3, 0.99)) * cp if shifted else None))
    lower = draw(st.floats(-0.4, 0.0))
    upper = lower + draw(st.floats(0.05, 0.8))
    return tuple(rows), lower, upper


def test_exact_yields_within_their_error_do_not_pick_the_side():
    # found by the property below: the output's mean about 8 sigma below the window [0,
    # 0.125] (mean -2 x 0.03125 - 2 x 0.046875 = -0.156), both sides' exact yields ~1e-16,
    # which differ by grid noise alone; the side is then the one of the lower Cpk
    rows = (Contributor("r0", -0.0078125, 0.0078125, sensitivity=-2.0, distribution="normal",
                        cp=1.0, cpk=0.5),
            Contributor("r1", -0.0625, 0.0625, sensitivity=0.5, distribution="normal", cp=1.0),
            Contributor("r2", 0.015625, 0.046875, sensitivity=-2.0, distribution="normal",
                        cp=1.0),
            Contributor("r3", 0.03125, 0.0625, sensitivity=-2.0, distribution="normal",
                        cp=1.0))
    result = run(Project(Settings("linear", 0.125, 0.0, "mm", yield_method="exact"), rows))
    sides = result.shift_sides.sides
    yields = [s.exact.yield_ for s in sides]
    assert abs(yields[0] - yields[1]) <= sum(s.exact.error_estimate for s in sides)
    assert result.shift_sides.basis == "cpk"
    assert result.evaluation.statistical["cpk"] == min(s.evaluation.statistical["cpk"]
                                                       for s in sides)


@given(data=chains())
@settings(max_examples=30, deadline=None)
def test_two_sided_report_is_never_better_than_the_centred_process(data):
    # the same rows centred (Cpk = Cp, same sigma): a translation family of a symmetric
    # unimodal output, whose yield falls away from the window centre, so the worse of the two
    # extreme shifts can never beat it; checked with the exact method and the normal Cpk
    rows, lower, upper = data
    settings_ = Settings("linear", upper, lower, "mm", yield_method="exact")
    result = run(Project(settings_, rows))
    centred = run(Project(settings_, tuple(dataclasses.replace(c, cpk=c.cp) for c in rows)))
    assert result.shift_sides is not None and centred.shift_sides is None
    grid = result.exact.error_estimate + centred.exact.error_estimate  # the method's own bound
    assert result.exact.yield_ <= centred.exact.yield_ + grid + 1e-12
    assert result.evaluation.statistical["cpk"] <= centred.evaluation.statistical["cpk"] + 1e-12
    # and the reported side is the worse of the two by the exact yield, where they differ by
    # more than the method's error
    sides = result.shift_sides.sides
    yields = [s.exact.yield_ for s in sides]
    if max(yields) - min(yields) > sum(s.exact.error_estimate for s in sides):
        assert result.exact.yield_ == min(yields)


def test_both_sides_share_the_monte_carlo_stream():
    # common random numbers: the same seed and samples for both sides, so rows without a
    # shift draw identical values and the comparison is paired
    result = run(chain_project(yield_method="monte-carlo"), RunOptions(samples=20_000, seed=11))
    up, down = (result.shift_sides.side(v).monte_carlo for v in (1.0, -1.0))
    assert up.samples == down.samples == 20_000
    # the shift moves the output by 2 * 3 sigma_A (Cp - Cpk) between the sides, exactly
    shift = 3 * 0.2 / (6 * 1.33) * 0.33
    assert up.mean - down.mean == pytest.approx(2 * shift, rel=1e-9)
    assert up.std == pytest.approx(down.std, rel=1e-9)


def test_exact_yield_of_the_reported_side_by_hand():
    # exact yield with the shift down: normal A and B, uniform C; P(0.05 <= gap <= 0.45) by
    # direct numerical integration over C of the normal CDF of A - B (scipy)
    from scipy import integrate
    from scipy.stats import norm

    sigma_a = 0.2 / (6 * 1.33)
    shift = 3 * sigma_a * 0.33
    sigma_ab = math.hypot(sigma_a, 0.1 / 6)

    def inside(c):  # gap = (A - B) - C with A - B ~ N(20 - shift, sigma_ab), C = 19.8 + c
        mean = 20.0 - shift - (19.8 + c)
        return (norm.cdf((0.45 - mean) / sigma_ab) - norm.cdf((0.05 - mean) / sigma_ab)) / 0.1

    expected = integrate.quad(inside, -0.05, 0.05, epsabs=1e-13)[0]
    result = run(chain_project())
    assert result.exact.yield_ == pytest.approx(expected, abs=1e-7)
    assert exact_yield(result.stack, 0.05, 0.45).yield_ == pytest.approx(expected, abs=1e-7)
    assert result.stack.shift_side == -1.0
