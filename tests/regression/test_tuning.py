"""`tiltrack tune`: a controller's gains searched by Optuna, each candidate scored through the
compiled batch loop. The search finds a known optimum, a stopped or killed study resumes to the
trials of one run straight through, it runs the same on Dask (a `LocalCluster` and a scheduler
of its own process), a bad spec is refused in one line before any work, and the best candidate's
scenario gives its score again with `tiltrack run`."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import require_extra
from tests.dask_cluster import scheduler_and_worker
from tiltrack.cli import main
from tiltrack.scenario import load_builtin
from tiltrack.sim.layout import METRIC_COLUMNS

require_extra("optuna")

from tiltrack.experiments import tuning  # noqa: E402

# One common scale s on eq. 12's rho, on the ideal loop with a static target: the errors decay
# at s rho_i beta_i (eq. 9), so the RMS error falls as s grows; the commands, and so the largest
# wheel speed (at the start), are s times those of s = 1. The fastest decay within a wheel
# limit L is s* = L / w(1).
LIMIT = 0.4
CLOSED_FORM = f"""
name = "closed_form"
controller = "tsai_song"
scenarios = ["static"]
seeds = 1
held_out = 1
objectives = ["rms_error_px"]
sampler = "tpe"
trials = 32
batch = 4
per_task = 2
seed = 0
[gains.rho]
scale = true
low = 0.25
high = 4.0
log = true
[constraints]
max_wheel_speed = {LIMIT}
"""


def _spec(text: str = CLOSED_FORM, **changes: object) -> tuning.TuneSpec:
    import tomllib

    return tuning.spec_from_dict(tomllib.loads(text) | changes, load_builtin)


def _trials(study: object) -> list[tuple[int, dict[str, float], tuple[float, ...]]]:
    return [(t.number, dict(t.params), tuple(t.values)) for t in study.get_trials()]  # type: ignore[attr-defined]


def test_the_search_finds_the_fastest_decay_within_the_wheel_limit(tmp_path: Path) -> None:
    spec = _spec()
    wheel = METRIC_COLUMNS.index("max_wheel_speed")
    at = tuning.score(spec, [{"rho": 1.0}, {"rho": 0.5}])[:, wheel]
    np.testing.assert_allclose(at[1], 0.5 * at[0], rtol=1e-9)  # the speeds scale with s
    best = LIMIT / at[0]
    study = tuning.run_tuning(spec, tmp_path / "study", in_process=True)
    found = tuning.best_scenario(spec, study)
    assert found is not None
    # Measured 0.682 against 0.697 (2.1 % under it, on the feasible side).
    assert abs(found[1]["rho"] - best) <= 0.05 * best, (found[1], best)
    assert found[1]["rho"] <= best * (1 + 1e-9)  # feasible: within the limit
    assert len(study.trials) == spec.trials


def test_a_study_stopped_or_killed_resumes_to_the_same_trials(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    spec = _spec(trials=20)
    straight = _trials(tuning.run_tuning(spec, tmp_path / "straight", in_process=True))
    # Stopped after two batches, then run again.
    tuning.run_tuning(spec, tmp_path / "stopped", in_process=True, stop_after=2)
    assert len(_trials(tuning.run_tuning(spec, tmp_path / "stopped", in_process=True,
                                         stop_after=0))) == 8
    assert _trials(tuning.run_tuning(spec, tmp_path / "stopped", in_process=True)) == straight
    # A smaller budget, then the larger one: it goes on from the same first trials.
    tuning.run_tuning(_spec(trials=12), tmp_path / "grown", in_process=True)
    assert _trials(tuning.run_tuning(spec, tmp_path / "grown", in_process=True)) == straight
    # Killed inside the third batch, after its candidates were asked for: they are scored
    # again from their stored values.
    calls = {"n": 0}
    real = tuning._Scoring.results

    def dies(self: object) -> object:
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(self)  # type: ignore[arg-type]

    monkeypatch.setattr(tuning._Scoring, "results", dies)
    with pytest.raises(KeyboardInterrupt):
        tuning.run_tuning(spec, tmp_path / "killed", in_process=True)
    monkeypatch.undo()
    assert _trials(tuning.run_tuning(spec, tmp_path / "killed", in_process=True)) == straight
    # And a resume with another spec is refused.
    with pytest.raises(tuning.ParameterError, match="holds the study of another spec"):
        tuning.run_tuning(_spec(trials=20, seed=1), tmp_path / "straight", in_process=True)


def test_on_a_local_cluster_and_on_a_scheduler_of_its_own_the_same_study(
        tmp_path: Path) -> None:
    require_extra("dask.distributed")
    (tmp_path / "closed.toml").write_text(CLOSED_FORM.replace("trials = 32", "trials = 12"))
    spec = str(tmp_path / "closed.toml")
    # As `tiltrack tune` runs: the first batches scored here while the cluster starts.
    assert main(["tune", spec, "--out", str(tmp_path / "here"), "--in-process"]) == 0
    assert main(["tune", spec, "--out", str(tmp_path / "local"), "--workers", "2"]) == 0
    tables = [(tmp_path / d / "trials.csv").read_text() for d in ("here", "local")]
    assert tables[0] == tables[1]
    assert len(list(csv.DictReader(tables[0].splitlines()))) == 12
    # Every batch on the workers: a LocalCluster's, and a scheduler's and a worker's started
    # as processes of their own.
    straight = _trials(tuning.run_tuning(_spec(trials=12), tmp_path / "straight", in_process=True))
    on_workers = _trials(tuning.run_tuning(_spec(trials=12), tmp_path / "workers", workers=2,
                                           start_here=False))
    with scheduler_and_worker(tmp_path) as address:
        remote = _trials(tuning.run_tuning(_spec(trials=12), tmp_path / "remote",
                                           scheduler=address, start_here=False))
    assert straight == on_workers == remote


def test_a_scheduler_that_cannot_be_reached_is_an_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Raised where the study runs, whether its batches waited for the cluster or not; from
    # the command line, one line and exit 2.
    require_extra("dask.distributed")
    import dask

    nobody = "tcp://127.0.0.1:9"
    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):  # (30 s by default)
        for start_here in (True, False):
            with pytest.raises(tuning.ParameterError, match=f"--scheduler: cannot reach {nobody}"):
                tuning.run_tuning(_spec(trials=64, batch=1), tmp_path / f"{start_here}",
                                  scheduler=nobody, start_here=start_here)
        capsys.readouterr()
        assert main(["tune", "tsai_song_tuning", "--out", str(tmp_path / "cli"),
                     "--scheduler", nobody]) == 2
    said = capsys.readouterr().err.strip().splitlines()
    assert len(said) == 1 and said[0].startswith(f"tiltrack: error: --scheduler: cannot reach {nobody}")


@pytest.mark.parametrize(("change", "says"), [
    ('[gains.beta]\nscale = true\nlow = 0.5\nhigh = 2.0\n',
     "tune.gains.beta.key: must be a gain of 'tsai_song' (rho)"),
    ('[gains.rho]\nscale = false\nlow = 0.01\nhigh = 2000.0\n',
     "tune.gains.rho.high: must be within controller.rho's range"),
    ('objectives = ["rms"]\n', "tune.objectives: must be metrics of"),
    ('trials = 0\n', "tune.trials: must be an integer in [1, 100000] (got 0)"),
])
def test_a_bad_spec_is_refused_in_one_line_before_any_work(
        change: str, says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import tomllib

    table = tomllib.loads(CLOSED_FORM)
    override = tomllib.loads(change)
    if "gains" in override:
        table["gains"] = override["gains"]
    else:
        table |= override
    import tomli_w

    (tmp_path / "bad.toml").write_text(tomli_w.dumps(table))
    assert main(["tune", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "out"),
                 "--in-process"]) == 2
    err = capsys.readouterr().err
    assert says in err and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()  # nothing written, not even the study


def test_the_best_candidates_scenario_runs_and_gives_its_score(tmp_path: Path) -> None:
    (tmp_path / "closed.toml").write_text(CLOSED_FORM.replace("trials = 32", "trials = 12"))
    assert main(["tune", str(tmp_path / "closed.toml"), "--out", str(tmp_path / "tuned"),
                 "--in-process"]) == 0
    summary = json.loads((tmp_path / "tuned" / "summary.json").read_text())
    assert main(["run", str(tmp_path / "tuned" / "best.toml"), "--out",
                 str(tmp_path / "run")]) == 0
    tallied = json.loads((tmp_path / "run" / "summary.json").read_text())["metrics"]["tallied"]
    # Its one search seed is trial 0, as `run` runs it: the same metrics, to the last digits.
    for metric in ("rms_error_px", "max_wheel_speed", "settling_time_s"):
        assert tallied[metric] == pytest.approx(summary["best"]["search"][metric], rel=1e-12)
    assert summary["best"]["controller"]["rho"] == pytest.approx(
        [summary["best"]["gains"]["rho"] * r for r in load_builtin("static").controller.rho])
    front = (tmp_path / "tuned" / "front.png").stat().st_size
    assert front > 10_000 and (tmp_path / "tuned" / "trials.parquet").exists()


def test_the_shipped_specs_load_and_give_each_controller_the_same_budget() -> None:
    from tiltrack.cli import _tuning_resolve
    from tiltrack.controllers import CONTROLLERS

    specs = [tuning.load_spec(tuning.shipped_spec(n), _tuning_resolve)
             for n in tuning.shipped_specs()]
    # Every controller but the learned one, whose training is its own budget (test_learning).
    assert {s.kind for s in specs} == set(CONTROLLERS) - {"learned"}
    assert len({(s.trials, s.seeds, s.held_out, s.objectives, s.sampler, s.constraints,
                 s.start_spread, s.start_seed) for s in specs}) == 1


def _default_trials(spec: tuning.TuneSpec) -> np.ndarray:
    """The default gains' objectives in each trial of the search's seeds, then the held-out
    ones: the suite's starts and faults, run apart from `tuning.score`."""
    import dataclasses

    from tiltrack.experiments import suite
    from tiltrack.sim.batch import random_trials
    from tiltrack.sim.engine import simulate_batch

    (scenario,) = spec.scenarios
    ours = suite.tuning_scenario()
    assert scenario == dataclasses.replace(ours, controller=dataclasses.replace(ours.controller,
                                                                               kind=spec.kind))
    count = spec.seeds + spec.held_out
    batch = simulate_batch(random_trials(scenario, count, suite.SUITE_SEED, *suite.START_SPREAD),
                           record_stride=None)
    return np.array([[batch.metrics(i)[m] for m in spec.objectives] for i in range(count)])


def test_the_shipped_specs_score_as_the_suite_runs_its_trials() -> None:
    # The suite's starts and faults: the default gains' score is the mean of the suite's
    # own trials of the tuning scenario (the same trials, computed apart).
    from tiltrack.cli import _tuning_resolve
    from tiltrack.experiments import suite

    spec = tuning.load_spec(tuning.shipped_spec("pbvs_tuning"), _tuning_resolve)
    assert (spec.start_spread, spec.start_seed) == (suite.START_SPREAD, suite.SUITE_SEED)
    defaults = tuning.default_values(spec)
    assert defaults is not None
    ours = tuning.score(spec, [defaults])[0]
    theirs = _default_trials(spec)[:spec.seeds].mean(axis=0)
    assert [ours[METRIC_COLUMNS.index(m)] for m in spec.objectives] == list(theirs)


# The baselines' defaults before this tuner (the suite's common-scale grid and its PID ratios).
GRID_DEFAULTS = {"ibvs": {"ibvs_gain": (20.0, 48.0, 16.0)},
                 "pbvs": {"pbvs_gain": (9.6, 25.6, 25.6)}}


@pytest.mark.parametrize("kind", ["ibvs", "pid", "pbvs"])
def test_the_baselines_defaults_are_not_dominated_on_the_tuning_scenario(
        kind: str, tmp_path: Path) -> None:
    # The shipped defaults are the tuned gains: the shipped study, a search around them, finds
    # no candidate better in both objectives by more than the seeds' spread (the standard
    # deviation of the default's trials over the search's and the held-out seeds).
    import dataclasses

    from tiltrack.cli import _tuning_resolve

    spec = tuning.load_spec(tuning.shipped_spec(f"{kind}_tuning"), _tuning_resolve)
    trials = _default_trials(spec)
    default, spread = trials[:spec.seeds].mean(axis=0), trials.std(axis=0)
    table = tuning.trial_table(spec, tuning.run_tuning(spec, tmp_path / "study", in_process=True))
    feasible = np.array(table["feasible"], bool)
    found = np.column_stack([np.array(table[m], float)[feasible] for m in spec.objectives])
    assert len(found) > spec.trials // 2
    beats = np.all(found < default - spread, axis=1)
    assert not beats.any(), found[beats]
    # The gains they replaced are beaten so by the same study (the check can fail).
    if kind in GRID_DEFAULTS:
        (scenario,) = spec.scenarios
        old = dataclasses.replace(scenario, controller=dataclasses.replace(
            scenario.controller, **GRID_DEFAULTS[kind]))
        before = tuning.score(dataclasses.replace(spec, scenarios=(old,)),
                              [tuning.default_values(spec) or {}])[0]
        before = np.array([before[METRIC_COLUMNS.index(m)] for m in spec.objectives])
        assert np.all(found < before - spread, axis=1).any(), (before, default)


def test_a_candidate_with_no_score_is_told_as_the_worst(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # A metric with nothing to average (say, no step in the second half with the target in
    # view) is NaN; Optuna refuses NaN, so the candidate is told inf, and is never the best.
    real, rms = tuning.score, METRIC_COLUMNS.index("rms_error_px")

    def unseen_above_two(spec: object, candidates: list[dict[str, float]],
                         held_out: bool = False) -> np.ndarray:
        rows = real(spec, candidates, held_out)  # type: ignore[arg-type]
        rows[[c["rho"] > 2.0 for c in candidates], rms] = np.nan
        return rows

    monkeypatch.setattr(tuning, "score", unseen_above_two)
    spec = _spec(trials=16)
    spec = tuning.TuneSpec(**{**spec.__dict__, "constraints": ()})  # the error alone
    study = tuning.run_tuning(spec, tmp_path / "study", in_process=True)
    told = [(t.params["rho"], t.values[0]) for t in study.get_trials()]
    assert len(told) == 16 and any(rho > 2.0 for rho, _ in told)
    assert all((value == np.inf) == (rho > 2.0) for rho, value in told)
    found = tuning.best_scenario(spec, study)
    assert found is not None and found[1]["rho"] <= 2.0


@pytest.mark.parametrize("command", ["tune", "sweep"])
def test_a_name_that_ships_nothing_is_refused_with_the_names_that_do(
        command: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    assert main([command, "nope", "--out", "o", "--in-process"]) == 2
    err = capsys.readouterr().err
    shipped = "tsai_song_tuning" if command == "tune" else "theorem2_map"
    assert f"{command}: 'nope' is neither a file nor one of" in err and shipped in err
    assert err.count("\n") == 1 and not (tmp_path / "o").exists()


def test_fronts_and_their_comparison_by_hand() -> None:
    # (error, effort) points worked out by hand: (1, 3) and (3, 1) are the front; (2, 2.5) is
    # on it too; (3, 3) and (2, 3.5) are dominated; a NaN is left out.
    points = np.array([[3.0, 3.0], [1.0, 3.0], [3.0, 1.0], [2.0, 2.5], [2.0, 3.5],
                       [np.nan, 0.0]])
    front = tuning.pareto_front(points)
    np.testing.assert_array_equal(front, [[3.0, 1.0], [2.0, 2.5], [1.0, 3.0]])
    lower = front - 0.5  # better in both: dominates
    assert tuning.compare_fronts(lower, front) == "dominates"
    assert tuning.compare_fronts(front, lower) == "is dominated by"
    # Fronts that cross: (2.5, 0.8) beats (3, 1), and nothing of `other` beats (2, 2.5) or
    # (1, 3), nor does anything of `front` beat (2.5, 0.8); the words give the efforts where the
    # first is not beaten, 2.5 and 3.
    other = np.array([[2.5, 0.8], [2.2, 2.4], [1.5, 2.9]])
    words = tuning.compare_fronts(front, other)
    assert words == "crosses (undominated at efforts 2.5-3)", words


def test_the_suite_reports_each_controllers_tuned_front(tmp_path: Path) -> None:
    from tiltrack.experiments import suite

    objectives, fronts = suite.tuned_fronts(["tsai_song", "pbvs"], lambda n: suite
                                            .tuning_resolve(n, load_builtin))
    assert objectives == ("rms_error_px", "effort_v_m") and set(fronts) == {"tsai_song", "pbvs"}
    for points, front in fronts.values():
        assert len(points) > len(front) >= 1
        assert not any(tuning._dominated(p, points) for p in front)  # each point undominated
    report = suite.fronts_report(objectives, fronts)
    row = next(line for line in report.splitlines() if line.startswith("| pbvs |"))
    assert row.endswith(f"| {tuning.compare_fronts(fronts['tsai_song'][1], fronts['pbvs'][1])} |")
