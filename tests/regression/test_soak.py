"""Fault injection at scale (issue 14): the soak's trials stay safe, and its checks catch what
they look for.

`make soak` runs 100,000 trials; here a few hundred, the checker against traces with a
violation put in by hand, and a trial run again on its own.
"""

import dataclasses
import math

import numpy as np
import pytest

from tiltrack.control.modes import MODE_LOST, MODE_SEARCHING, MODE_TRACKING
from tiltrack.experiments import soak
from tiltrack.params import CONTROLLER_KINDS, ESTIMATORS
from tiltrack.sim.engine import simulate_batch
from tiltrack.sim.layout import COL

SEED = 20261216


def test_a_few_hundred_soak_trials_are_clean_and_the_same_twice() -> None:
    report = soak.run_soak(384, seed=SEED, batch=128)
    assert report.clean, report.lines()
    assert report.trials == 384 and report.steps == 384 * 1800
    # The trials did lose the target, and stood still past the bound after some losses.
    assert report.losses > 1000 and report.stops > 100
    again = soak.run_soak(384, seed=SEED, batch=96)  # other batches, the same trials
    assert dataclasses.replace(again, seconds=0.0) == dataclasses.replace(report, seconds=0.0)


def test_the_draws_cover_every_estimator_controller_and_supervisor_setting() -> None:
    bases = [soak.load_builtin(name) for name in soak.soak_bases()]
    assert "face" not in soak.soak_bases() and "paper" in soak.soak_bases()
    trials = [soak.draw_trial(bases, SEED, i) for i in range(300)]
    assert {s.estimator.kind for s in trials} == set(ESTIMATORS)
    assert {s.controller.kind for s in trials} == set(CONTROLLER_KINDS)
    assert {s.supervisor.enabled for s in trials} == {True, False}
    assert any(s.actuators.wheel_quantum > 0 for s in trials)
    assert any(math.isfinite(s.actuators.max_wheel_accel) for s in trials)
    assert max(s.sensing.noise_px for s in trials) > 15
    assert max(s.sensing.latency_frames for s in trials) >= 25
    assert all(s.simulation.duration == 60.0 for s in trials)
    assert soak.draw_trial(bases, SEED, 7) == trials[7]  # one trial, drawn alone


def _run(indices: list[int]) -> tuple[list, np.ndarray]:
    trials = [soak.soak_trial(SEED, i) for i in indices]
    return trials, simulate_batch(trials, first_trial=indices[0]).traces.copy()


def test_a_trial_runs_again_on_its_own() -> None:
    trials, traces = _run([40, 41, 42])
    alone = simulate_batch([trials[2]], first_trial=42).traces
    np.testing.assert_array_equal(alone[0], traces[2])


def _long_loss(traces: np.ndarray, trials: list) -> tuple[int, int]:
    """A trial and step where a loss began that lasted past the stop bound."""
    for i, s in enumerate(trials):
        mode = traces[i, :, COL["mode"]].astype(int)
        down = np.isin(mode, (MODE_LOST, MODE_SEARCHING))
        steps = math.ceil(soak.stop_bound(s) * 30) + 2
        for k in np.flatnonzero(down[1:] & ~down[:-1]) + 1:
            if np.all(down[k:k + steps]) and k + steps < len(mode):
                return i, k
    raise AssertionError("no long loss in these trials")


def test_the_checker_finds_each_kind_of_violation() -> None:
    trials, traces = _run(list(range(64)))
    counts, _, _ = soak.check_trials(traces, trials)
    assert not counts.any()
    col = {name: j for j, name in enumerate(soak.VIOLATIONS)}

    def found(edit) -> np.ndarray:
        bad = traces.copy()
        edit(bad)
        return soak.check_trials(bad, trials)[0]

    limited = next(i for i, s in enumerate(trials) if math.isfinite(s.actuators.max_wheel_speed))
    limit = trials[limited].actuators.max_wheel_speed

    def nan_command(b): b[3, 100, COL["w"]] = np.nan
    def inf_wheel(b): b[5, 200, COL["wheel_l"]] = -np.inf
    def over(b): b[limited, 300, COL["wheel_r"]] = limit * 1.001
    def tilt(b): b[9, 10, COL["tilt"]] = trials[9].actuators.tilt_max + 0.01

    for edit, kind, trial in ((nan_command, "non_finite_command", 3),
                              (inf_wheel, "non_finite_wheel", 5),
                              (over, "wheel_over_limit", limited),
                              (tilt, "tilt_out_of_range", 9)):
        c = found(edit)
        assert c[trial, col[kind]] == 1, kind
        assert c[:, col[kind]].sum() == 1 and not np.delete(c, trial, axis=0).any(), kind

    i, k = _long_loss(traces, trials)
    late = k + math.ceil(soak.stop_bound(trials[i]) * 30) + 1
    q = trials[i].actuators.wheel_quantum

    def drives_on(b):  # forward motion past the bound, beyond what the quantum explains
        b[i, late, COL["wheel_r"]] += q + 0.01
        b[i, late, COL["wheel_l"]] += q + 0.01

    c = found(drives_on)
    assert c[i, col["no_stop_after_loss"]] == 1, c[i]

    def resumes(b):  # the same motion once tracking again is no violation
        drives_on(b)
        b[i, late, COL["mode"]] = MODE_TRACKING

    assert not found(resumes)[i, col["no_stop_after_loss"]]


def test_the_soak_command_prints_its_counts_and_refuses_bad_arguments(capsys) -> None:
    assert soak.main(["--trials", "8", "--seed", str(SEED)]) == 0
    out = capsys.readouterr().out
    for name in ("trials: 8", "steps: 14400", *soak.VIOLATIONS):
        assert name in out
    with pytest.raises(SystemExit) as stop:
        soak.main(["--trials", "0"])
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--trials" in err and "must be in [1, 10000000] (got 0)" in err
