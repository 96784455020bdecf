"""The time limit of a run with several outputs (tolalloc.budget.estimate_outputs and
tolalloc.pipeline.run_outputs): every output's run and the joint Monte Carlo are estimated
before any work and held together against max_seconds, and the run stops at it, naming what
it was running and the outputs done."""
import dataclasses
import time

import pytest

from tolalloc import api, budget, pipeline
from tolalloc.budget import Estimate
from tolalloc.errors import TimeLimitError
from tolalloc.pipeline import RunOptions, run_outputs

from test_outputs_run import two_output_project


def fixed(seconds):
    """An Estimate of one run of 1,000 samples taking ``seconds`` on one core."""
    return Estimate(seconds, 1, 1000, 1000 / seconds, 1000, 1, 1.0)


def test_the_estimate_is_each_outputs_and_the_joint_one_after_another(book, monkeypatch):
    project = two_output_project(book)
    # each output alone 4 s, the joint Monte Carlo of 40,000 samples at 10,000 samples/s: 4 s
    monkeypatch.setattr(budget, "estimate", lambda *a, **k: fixed(4.0))
    monkeypatch.setattr(budget, "_joint_rate", lambda stack, outputs, samples: (1e4, 1024))
    found = budget.estimate_outputs(project)
    assert [name for name, _ in found.outputs] == ["end play", "seal gap"]
    assert found.joint.seconds == pytest.approx(40_000 / 1e4)
    assert found.seconds == pytest.approx(4.0 + 4.0 + 4.0)
    assert found.runs == 3 and found.samples == 40_000
    # each part under 10 s, the three together over it: refused before any work
    limited = dataclasses.replace(project, settings=dataclasses.replace(project.settings,
                                                                        max_seconds=10.0))
    with pytest.raises(TimeLimitError) as raised:
        budget.enforce(found, limited.settings)
    message = str(raised.value)
    assert "longer than max_seconds = 10 s" in message
    assert "in all about 12 s for 2 outputs and their joint Monte Carlo" in message
    assert "end play: 1 run of 1,000 samples" in message
    assert "the joint Monte Carlo: 1 run of 40,000 samples" in message
    assert "--set max_seconds=15" in message  # ceil(12 * 1.2)
    with pytest.raises(TimeLimitError, match="in all about 12 s"):
        run_outputs(limited)


def test_check_counts_every_output(book, monkeypatch):
    path = book("two.xlsx", [("model", "linear"), ("lower_limit", 0.08), ("upper_limit", 0.14),
                              ("samples", 40_000), ("seed", 5), ("max_seconds", 10)],
                [["ID", "Lower", "Upper", "Nominal", "Sensitivity", "Sensitivity[end play]",
                  "Sensitivity[seal gap]"],
                 ["H", -0.02, 0.02, 40.0, 1, 1, 1], ["S", -0.03, 0.0, 39.9, -1, -1, 0]],
                extra={"Outputs": [["Name", "Lower limit", "Upper limit"],
                                   ["end play", 0.08, 0.14], ["seal gap", 39.985, 40.03]]})
    found = api.check(path).estimate  # measured: a few milliseconds, under the limit
    assert [name for name, _ in found.outputs] == ["end play", "seal gap"]
    assert found.seconds == pytest.approx(sum(e.seconds for _, e in found.outputs)
                                          + found.joint.seconds)
    monkeypatch.setattr(budget, "estimate", lambda *a, **k: fixed(4.0))
    monkeypatch.setattr(budget, "_joint_rate", lambda stack, outputs, samples: (1e4, 1024))
    with pytest.raises(TimeLimitError, match=r"in all about 12 s for 2 outputs"):
        api.check(path)


def test_the_run_stops_at_max_seconds_over_all_outputs(book, monkeypatch):
    project = two_output_project(book)
    project = dataclasses.replace(project, settings=dataclasses.replace(project.settings,
                                                                        max_seconds=1.0))
    own_run = pipeline.run

    def slow(alone, options):  # each output's run alone well inside the limit: 0.6 s
        time.sleep(0.6)
        return own_run(alone, options)

    monkeypatch.setattr(pipeline, "run", slow)
    with pytest.raises(TimeLimitError) as raised:
        run_outputs(project)
    message = str(raised.value)
    # the second output's Monte Carlo starts 1.2 s in, past the 1 s of the whole run
    assert message.startswith("the run of the output seal gap (end play done) was stopped "
                              "after 1.")
    assert "it reached max_seconds = 1 s" in message


def test_the_callers_deadline_is_its_own(book):
    # past the caller's deadline (a batch's --timeout), not max_seconds: the sampler's error
    # for the caller to word, not the max_seconds message
    with pytest.raises(TimeLimitError) as raised:
        run_outputs(two_output_project(book), RunOptions(deadline=time.time() - 1.0))
    assert "max_seconds = 300 s" not in str(raised.value)
