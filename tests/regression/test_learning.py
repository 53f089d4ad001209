"""The learned controller (`kind = "learned"`, `tiltrack.experiments.learning`): CMA-ES from a
robot that does not move reaches a stated score within a small budget on the held-out seeds,
the same run twice gives the same weights, the weights it writes run as a scenario's
controller, and a bad budget is one line."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import require_extra
from tiltrack.params import Controller, ParameterError
from tiltrack.scenario import load_scenario
from tiltrack.sim.layout import METRIC_COLUMNS

require_extra("cmaes")
require_extra("optuna")

from tiltrack.experiments import learning, suite, tuning  # noqa: E402

# The stated score of the small budget: 40 generations of 12 on one seed (480 candidates, about
# 2 s here) track the tuning scenario's circle on the held-out seeds within 1 px RMS, no trial
# failing, where the start (W = 0) fails. CMA-ES's outcome moves with a build's rounding
# (docs/learning.md); the sampler's seeds 0-7 reach 0.31-0.55 px here, so the bound is not a
# property of one draw.
SMALL = learning.Training(generations=40, population=12, seeds=1, held_out=2)
STATED_RMS_PX = 1.0


def _values(spec: tuning.TuneSpec, weights: tuple[float, ...]) -> dict[str, float]:
    """A candidate of the training's spec: its searched weights, by name."""
    return {g.name: weights[g.channel] for g in spec.gains if g.channel is not None}


def test_cma_es_learns_to_track_from_nothing_within_its_budget() -> None:
    spec = learning.training_spec(SMALL)
    start = tuning.score(spec, [{g.name: 0.0 for g in spec.gains}], held_out=True)
    assert learning.fitness(start, SMALL)[0] >= learning.FAILURE_COST  # W = 0 loses the target
    result = learning.learn(SMALL)
    assert result.metric("failed", held_out=True) == 0.0
    assert result.metric("rms_error_px", held_out=True) < STATED_RMS_PX
    least = result.history[:, 2]
    assert np.all(np.diff(least) <= 0) and least[-1] < least[0] / 10
    # The result's own scores are the tuner's of its weights, held-out seeds after the search's.
    again = tuning.score(spec, [_values(spec, result.weights)], held_out=True)
    np.testing.assert_array_equal(again[0], result.held_out)


def test_the_same_training_gives_the_same_weights() -> None:
    tiny = dataclasses.replace(SMALL, generations=3, population=4)
    first, second = learning.learn(tiny), learning.learn(tiny)
    assert first.weights == second.weights
    np.testing.assert_array_equal(first.history, second.history)
    other = learning.learn(dataclasses.replace(tiny, seed=1))
    assert other.weights != first.weights


def test_the_written_weights_run_as_the_scenario_controller(tmp_path: Path) -> None:
    assert learning.main(["--out", str(tmp_path), "--generations", "2", "--population",
                          "4"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["history.csv", "learned.toml",
                                                          "report.md"]
    s = load_scenario(tmp_path / "learned.toml")
    assert s.controller.kind == "learned" and len(s.controller.learned_weights) == 18
    rows = (tmp_path / "history.csv").read_text().splitlines()
    assert rows[0] == "generation,least,median,least_so_far" and len(rows) == 3
    assert "| held out |" in (tmp_path / "report.md").read_text()


def test_the_learned_controller_is_placed_on_the_fronts_by_its_shipped_weights() -> None:
    objectives, fronts = suite.tuned_fronts(["learned"], lambda n: suite.tuning_resolve(
        n, lambda m: load_scenario(m)))
    points, front = fronts["learned"]
    spec = learning.training_spec(learning.TRAINING)
    shipped = Controller().learned_weights
    # The shipped policy is one the mirror maps to itself: the weights not searched are 0.
    searched = {g.channel for g in spec.gains}
    assert len(searched) == 10
    assert all(w == 0.0 for i, w in enumerate(shipped) if i not in searched)
    row = tuning.score(spec, [_values(spec, shipped)])[0]
    expected = [row[METRIC_COLUMNS.index(m)] for m in objectives]
    np.testing.assert_allclose(points, [expected], rtol=1e-12)
    np.testing.assert_array_equal(front, points)


@pytest.mark.parametrize(("change", "message"), [
    ({"generations": 0}, r"^training\.generations: must be an integer in \[1, 100000\] \(got 0\)$"),
    ({"population": 1}, r"^training\.population: must be an integer in \[2, 10000\] \(got 1\)$"),
    ({"sigma": math.nan}, r"^training\.sigma: must be in \(0, 1000\] \(got nan\)$"),
    ({"bound": 2000.0}, r"^training\.bound: must be in \(0, 1000\] \(got 2000\.0\)$"),
    ({"seeds": True}, r"^training\.seeds: must be an integer in \[1, 1000\] \(got True\)$"),
])
def test_a_bad_budget_is_one_line(change: dict[str, object], message: str) -> None:
    with pytest.raises(ParameterError, match=message):
        dataclasses.replace(learning.TRAINING, **change)
