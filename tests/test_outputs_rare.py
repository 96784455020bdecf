"""Bounds on the joint failure rate of several outputs at ppm level from each output's own
rare-event yield (tolalloc.outputs.joint_failure_bounds, OutputsRunResult.joint_rare): at
least the largest output's rate, at most their sum (Boole's inequality), checked against the
joint failure rate of a shared-row normal system by quadrature."""
import json
import math
import re

import pytest
from scipy.integrate import quad
from scipy.stats import norm

from tolalloc import api
from tolalloc.errors import InputError
from tolalloc import document as layout
from tolalloc.htmlreport import render_html
from tolalloc.outputs import joint_failure_bounds
from tolalloc.rare import SIDE_CONFIDENCE, RareYield, SideEstimate
from test_htmlreport import check_numbers, number_spans

# H, S, L normal, sigma = band width / 6; end play = H - S, seal gap = H - L share H
S_H, S_S, S_L = 0.04 / 6, 0.03 / 6, 0.02 / 6
SIGMA_END, SIGMA_SEAL = math.hypot(S_H, S_S), math.hypot(S_H, S_L)
# windows at 4.5 and 4.3 sigma about each output's mean (0.1 and 40.0): rates of 6.8 and
# 17 ppm
K_END, K_SEAL = 4.5, 4.3
END = (0.1 - K_END * SIGMA_END, 0.1 + K_END * SIGMA_END)
SEAL = (40.0 - K_SEAL * SIGMA_SEAL, 40.0 + K_SEAL * SIGMA_SEAL)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from conftest import write_book

    path = write_book(
        tmp_path_factory.mktemp("rare") / "two.xlsx",
        [("model", "linear"), ("samples", 20_000), ("seed", 7), ("rare_yield", "yes"),
         ("yield_method", "both")],
        [["ID", "Lower", "Upper", "Nominal", "Distribution", "Sensitivity[end play]",
          "Sensitivity[seal gap]"],
         ["H", -0.02, 0.02, 40.0, "normal", 1, 1],
         ["S", -0.015, 0.015, 39.9, "normal", -1, None],
         ["L", -0.01, 0.01, 0.0, "normal", None, -1]],
        {"Outputs": [["Name", "Lower limit", "Upper limit"], ["end play", *END],
                     ["seal gap", *SEAL]]})
    return api.load(path).run_outputs()


def test_the_bounds_hold_the_joint_failure_rate(run):
    bounds = run.run.joint_rare
    # each output alone: 2 Phi(-k), its two sides (the rare-event yield of a linear stack is
    # the exact convolution)
    p_end, p_seal = 2 * norm.sf(K_END), 2 * norm.sf(K_SEAL)
    assert bounds.rates == pytest.approx({"end play": p_end, "seal gap": p_seal}, rel=1e-3)
    assert bounds.low == pytest.approx(p_seal, rel=1e-3) and bounds.worst == "seal gap"
    assert bounds.high == pytest.approx(p_end + p_seal, rel=1e-3)

    # the joint failure rate by quadrature over H = h: given h the two outputs are independent
    def inside(mean, sigma, lower, upper):
        return norm.cdf((upper - mean) / sigma) - norm.cdf((lower - mean) / sigma)

    def failing(h):
        both = inside(39.9, S_S, h - END[1], h - END[0]) * inside(0.0, S_L, h - SEAL[1],
                                                                   h - SEAL[0])
        return norm.pdf(h, 40.0, S_H) * (1.0 - both)
    joint, _ = quad(failing, 40.0 - 12 * S_H, 40.0 + 12 * S_H, epsabs=1e-15, limit=400,
                    points=[40.0])
    assert bounds.low <= joint <= bounds.high
    # the shared housing makes the two fail together at times: strictly inside the bounds
    assert joint < 0.999 * bounds.high
    low, high = bounds.interval
    assert low <= joint <= high
    assert bounds.confidence == 1.0  # every side exact: no sampling interval is combined


def side(name, method, estimate, width):
    return SideEstimate(name, method, estimate, (estimate - width, estimate + width))


def test_the_interval_and_its_confidence():
    rares = {"a": RareYield(side("below", "importance-sampling", 3e-6, 1e-6),
                            side("above", "exact", 1e-6, 0.0), ""),
             "b": RareYield(side("below", "monte-carlo", 2e-6, 1.5e-6),
                            side("above", "subset-simulation", 0.5e-6, 0.2e-6), "")}
    bounds = joint_failure_bounds(rares, SIDE_CONFIDENCE)
    assert bounds.rates == pytest.approx({"a": 4e-6, "b": 2.5e-6})
    assert (bounds.low, bounds.high) == pytest.approx((4e-6, 6.5e-6))
    # low: the larger of the outputs' interval lows, 3 - 1 + 1 = 3 and 0.5 + 0.3 = 0.8 ppm;
    # high: the sum of their highs, (4 + 1) + (3.5 + 0.7) = 9.2 ppm
    assert bounds.interval == pytest.approx((3e-6, 9.2e-6))
    # three sampled sides of 95 % each (the exact one not counted): at least 1 - 3 x 0.05
    assert bounds.confidence == pytest.approx(0.85)
    assert bounds.worst == "a"


def test_json_summary_and_report_say_the_bounds(run, tmp_path):
    document = run.to_dict()
    assert layout.problems(json.loads(json.dumps(document))) == []
    section = document["outputs"]["joint_rare"]
    assert section == run.run.joint_rare.to_dict()
    assert "joint failure " in run.summary() and "the largest: seal gap" in run.summary()
    path = tmp_path / "run.json"
    path.write_text(json.dumps(document), encoding="utf-8")
    html = render_html(path)
    assert check_numbers(number_spans(html), document) > 50
    found = re.search(r'data-joint-rare="1">(.*?)</dd>', html, re.S).group(1)
    assert 'data-key="outputs.joint_rare.failure_low"' in found
    assert 'data-key="outputs.joint_rare.interval.1"' in found


def test_no_bounds_without_every_outputs_rare_yield(book):
    path = book("plain.xlsx", [("model", "linear"), ("samples", 2_000), ("seed", 7)],
                [["ID", "Lower", "Upper", "Nominal", "Sensitivity[a]", "Sensitivity[b]"],
                 ["H", -0.02, 0.02, 40.0, 1, 1]],
                {"Outputs": [["Name", "Lower limit", "Upper limit"], ["a", 39, 41],
                             ["b", 39, 41]]})
    result = api.load(path).run_outputs()
    assert result.run.joint_rare is None
    assert result.to_dict()["outputs"]["joint_rare"] is None


def test_an_open_window_with_the_rare_yield_is_refused_before_any_work(book):
    # the rare-event yield is of a window with both limits; an output without one is named
    # at its cell before any output runs
    path = book("open.xlsx", [("model", "linear"), ("samples", 2_000), ("rare_yield", "yes")],
                [["ID", "Lower", "Upper", "Nominal", "Sensitivity[a]", "Sensitivity[b]"],
                 ["H", -0.02, 0.02, 40.0, 1, 1]],
                {"Outputs": [["Name", "Lower limit", "Upper limit"], ["a", 39, 41],
                             ["b", 39, None]]})
    with pytest.raises(InputError) as raised:
        api.load(path).run_outputs()
    assert raised.value.problems == [
        "Outputs!C3: the output 'b' has no upper limit, and the rare-event yield (rare_yield) "
        "is of a window with both: give it one, or run without the rare-event yield (--set "
        "rare_yield=no)"]
