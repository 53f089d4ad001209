"""The benchmark suite (`tiltrack suite`) and the tuning of its controllers."""

import csv
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import require_extra
from tests.oracle.metrics import trial_metrics
from tiltrack.cli import main
from tiltrack.experiments import suite
from tiltrack.params import CONTROLLER_KINDS
from tiltrack.sim.engine import simulate, simulate_batch
from tiltrack.sim.layout import METRIC_COLUMNS


@pytest.fixture(scope="module")
def rows() -> list[suite.TrialRow]:
    return suite.run_suite(seeds=2)


def test_the_suite_has_every_cell(rows: list[suite.TrialRow]) -> None:
    assert len(suite.SUITE) >= 12
    assert len(rows) == len(suite.SUITE) * len(CONTROLLER_KINDS) * 2
    controllers, scenarios, _, spread = suite.summary_table(rows)
    assert controllers == list(CONTROLLER_KINDS) and scenarios == list(suite.SUITE)
    for metric in suite.METRICS:
        table = suite.summary_table(rows, metric)[2]
        if metric == "settling_time_s":  # NaN: an error never settled (the tally test holds it)
            assert np.isfinite(table).mean() > 0.5
            table = np.nan_to_num(table, nan=0.0)
        assert np.all(np.isfinite(table)), metric
    # The seeds differ (the robot's start is drawn per trial), the controllers meet the same.
    assert np.any(spread > 0)
    starts = {(r.scenario, r.trial) for r in rows}
    assert len(starts) == len(suite.SUITE) * 2


@pytest.mark.parametrize("kind", CONTROLLER_KINDS)
def test_the_mirrored_circle_gives_the_mirrored_result(kind: str) -> None:
    # circle_right is circle_left reflected in the plane x = 0 (the target's start and turn):
    # from the same unperturbed start, every controller's metrics are the same.
    left, right = (simulate_batch([suite.suite_scenario(name, kind)], record_stride=None
                                  ).metrics(0) for name in ("circle_left", "circle_right"))
    for metric in suite.METRICS:
        assert left[metric] == pytest.approx(right[metric], rel=1e-6, abs=1e-9, nan_ok=True), metric


def test_the_mirrored_circle_in_the_physics_world_gives_the_mirrored_result() -> None:
    # MuJoCo's robot is symmetric about its axis, as its floor is: from the same unperturbed
    # start, the mirrored circles' metrics are the same there too (to 1e-12 here).
    require_extra("mujoco")
    import dataclasses

    for kind in ("tsai_song", "pid"):
        left, right = (simulate_batch([dataclasses.replace(s, world=dataclasses.replace(
            s.world, engine="mujoco"))], record_stride=None).metrics(0)
            for s in (suite.suite_scenario(name, kind) for name in ("circle_left",
                                                                    "circle_right")))
        for metric in suite.METRICS:
            assert left[metric] == pytest.approx(right[metric], rel=1e-6, abs=1e-9, nan_ok=True), metric
    # run_suite's trials run in the world it is given.
    physical = suite.run_suite(["tsai_song"], 1, ["circle_left"], engine="mujoco")[0].metrics
    kinematic = suite.run_suite(["tsai_song"], 1, ["circle_left"])[0].metrics
    assert physical["rms_error_px"] != kinematic["rms_error_px"]


@pytest.mark.parametrize("kind", CONTROLLER_KINDS)
def test_the_loop_tallies_the_metrics_of_its_trace(kind: str) -> None:
    # Kept without a trace, step by step in the compiled loop (`tiltrack.sim.tally`), the
    # metrics are those numpy computes from the whole trace (tests/oracle/metrics.py), on every
    # suite scenario: faults, occlusions, losses, a target out of reach, each controller.
    for name in suite.SUITE:
        scenario = suite.suite_scenario(name, kind)
        tallied = simulate_batch([scenario], record_stride=None).metrics(0)
        oracle = trial_metrics(simulate(scenario))
        for metric in METRIC_COLUMNS:
            np.testing.assert_allclose(tallied[metric], oracle[metric], rtol=1e-12, atol=0,
                                       err_msg=f"{name}, {metric}")
        assert tallied["converged"] + tallied["lost"] <= 1.0


def test_the_controllers_are_tuned_on_a_scenario_apart_from_the_suite() -> None:
    # (The tuning itself, and the defaults it gave: tests/regression/test_tuning.py.)
    assert suite.tuning_scenario().name not in suite.SUITE
    assert all(s.name != "tuning" for s in (suite.suite_scenario(n, "pid") for n in suite.SUITE))


def test_suite_command_writes_its_table_report_and_figures(tmp_path: Path) -> None:
    require_extra("pyarrow")
    import pyarrow.parquet as pq

    assert main(["suite", "--controllers", "tsai_song", "pbvs", "--seeds", "1", "--out",
                 str(tmp_path)]) == 0
    names = {p.name for p in tmp_path.iterdir()}
    assert names == {"suite.csv", "suite.md", "suite.parquet", "suite_heatmap.png",
                     "suite_bars.png", "tuning_fronts.png"}  # (the fronts: Optuna, studies)
    with (tmp_path / "suite.csv").open() as f:
        table = list(csv.DictReader(f))
    assert len(table) == 2 * len(suite.SUITE)
    assert set(table[0]) == {"controller", "scenario", "trial", *suite.METRICS}
    parquet = pq.read_table(tmp_path / "suite.parquet").to_pydict()
    np.testing.assert_allclose(parquet["rms_error_px"],
                               [float(r["rms_error_px"]) for r in table], rtol=1e-8)
    report = (tmp_path / "suite.md").read_text()
    assert all(name in report for name in suite.SUITE)
    assert "| pbvs | " in report.split("Pareto fronts")[1]  # and each controller's front
    assert main(["suite", "--controllers", "lqr", "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()
