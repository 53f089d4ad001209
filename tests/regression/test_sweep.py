"""Sweeps (`tiltrack sweep`): deterministic whatever the chunking and the workers, on a real
Dask LocalCluster, resumable, and bad specs refused before any work."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import require_extra
from tiltrack.cli import _resolve, main
from tiltrack.experiments import sweep
from tiltrack.params import ParameterError

BASE = """
name = "short_noisy"
[target]
width = 0.12
motion = "diff_drive"
z = 1.40
x = 0.30
y = 0.20
heading = 3.141592653589793
wheel_right = 0.12
wheel_left = 0.09
wheel_base = 0.40
[simulation]
duration = 6.0
seed = 3
[sensing]
noise_px = 0.5
drop_probability = 0.1
outlier_probability = 0.02
"""

SPEC = """
base = "base.toml"
trials = 3
chunk = {chunk}
[[axis]]
key = "nominal.fx_error"
values = [-0.2, 0.0, 0.2]
[[axis]]
key = "controller.rho"
scale = [0.5, 1.0]
"""


def plain(rows: np.ndarray) -> np.ndarray:
    """Structured rows as a float table (NaN equal to NaN in the comparisons)."""
    return np.stack([rows[name].astype(float) for name in rows.dtype.names], axis=1)


def write_spec(folder: Path, chunk: int = 4, spec: str = SPEC) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "base.toml").write_text(BASE)
    path = folder / "spec.toml"
    path.write_text(spec.format(chunk=chunk))
    return path


def test_the_chunking_does_not_change_a_number(tmp_path: Path) -> None:
    one = sweep.load_spec(write_spec(tmp_path / "a", chunk=1), _resolve)
    seven = sweep.load_spec(write_spec(tmp_path / "b", chunk=7), _resolve)
    assert len(sweep.chunk_plan(one)) == 18 and len(sweep.chunk_plan(seven)) == 3
    a = sweep.run_sweep(one, tmp_path / "a" / "out", in_process=True)
    b = sweep.run_sweep(seven, tmp_path / "b" / "out", in_process=True)
    np.testing.assert_array_equal(plain(a), plain(b))
    # The trials differ (their faults and the points), each trial's faults its own.
    assert len({(r["rms_error_px"], r["max_error_px"]) for r in a}) == len(a)
    assert np.array_equal(a["trial"], np.arange(18)) and np.array_equal(a["point"], np.repeat(
        np.arange(6), 3))


def test_a_sweep_on_a_local_dask_cluster_is_the_sweep_in_process(tmp_path: Path) -> None:
    require_extra("dask.distributed")
    spec = sweep.load_spec(write_spec(tmp_path), _resolve)
    here = sweep.run_sweep(spec, tmp_path / "here", in_process=True)
    on_dask = sweep.run_sweep(spec, tmp_path / "dask", workers=2)
    np.testing.assert_array_equal(plain(here), plain(on_dask))


def test_an_interrupted_sweep_resumed_is_the_whole_sweep(tmp_path: Path) -> None:
    spec = sweep.load_spec(write_spec(tmp_path), _resolve)
    whole = sweep.run_sweep(spec, tmp_path / "whole", in_process=True)
    # Interrupted after three of its five chunks: the others are not on disk.
    out = tmp_path / "resumed"
    shutil.copytree(tmp_path / "whole", out)
    for index in (1, 4):
        (out / "chunks" / f"{index:05d}.npy").unlink()
    kept = {p.name: p.stat().st_mtime_ns for p in (out / "chunks").iterdir()}
    done: list[int] = []
    resumed = sweep.run_sweep(spec, out, in_process=True, progress=done.append)
    np.testing.assert_array_equal(plain(resumed), plain(whole))
    assert done[0] == 18 - 4 - 2  # the chunks on disk count as done, and are not rerun
    assert all((out / "chunks" / name).stat().st_mtime_ns == t for name, t in kept.items())


@pytest.mark.parametrize(("change", "reason"), [
    ("colour = 1\n", "sweep.colour: must be one of axis, base, chunk"),
    ('[[axis]]\nkey = "sensing.noise_px"\nvalues = []\n',
     "sweep.axis[2].values: must be a non-empty list of finite numbers"),
    ('[[axis]]\nkey = "sensing.noise_pixels"\nvalues = [1.0]\n',
     "sweep.axis[2].key: must be a scenario key 'section.field'"),
    ('[[axis]]\nkey = "sensing.noise_px"\nvalues = [1.0, 80.0]\n',
     "sensing.noise_px: must be in [0, 50] px (got 80.0)"),
])
def test_a_bad_spec_is_one_line_and_exit_2_before_any_work(tmp_path: Path, change: str,
                                                            reason: str,
                                                            capsys: pytest.CaptureFixture[str]
                                                            ) -> None:
    spec = write_spec(tmp_path, spec=SPEC + change if not change.startswith("colour")
                      else change + SPEC)
    with pytest.raises(ParameterError) as info:
        sweep.load_spec(spec, _resolve)
    assert reason in str(info.value) and "\n" not in str(info.value)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out"), "--in-process"]) == 2
    assert reason in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_sweep_command_writes_its_table_and_maps(tmp_path: Path) -> None:
    require_extra("pyarrow")
    import pyarrow.parquet as pq

    spec = write_spec(tmp_path)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out"), "--in-process"]) == 0
    names = {p.name for p in (tmp_path / "out").iterdir()}
    assert {"trials.csv", "trials.parquet", "maps.png", "chunks"} <= names
    table = pq.read_table(tmp_path / "out" / "trials.parquet").to_pydict()
    assert len(table["trial"]) == 18
    assert sorted(set(table["nominal.fx_error"])) == [-0.2, 0.0, 0.2]
    assert sorted(set(table["controller.rho"])) == [0.5, 1.0]


def test_a_worker_killed_mid_sweep_changes_no_number(tmp_path: Path) -> None:
    # On a cluster of two workers, one is killed as soon as the first chunk is in: Dask
    # reschedules what it held (its nanny starts a new worker) and the sweep gives the numbers
    # of the sweep run in-process.
    require_extra("dask.distributed")
    import os
    import signal

    from dask.distributed import LocalCluster

    spec = sweep.load_spec(write_spec(tmp_path, chunk=2), _resolve)
    here = sweep.run_sweep(spec, tmp_path / "here", in_process=True)
    killed: list[int] = []  # the trials done when the worker was killed
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as cluster:

        def kill_one(done: int) -> None:
            if done > 0 and not killed:  # SIGKILL, as a crash would: no goodbye to the scheduler
                nanny = cluster.workers[sorted(cluster.workers)[0]]
                process = nanny.process.process
                killed.append(done)
                os.kill(process.pid, signal.SIGKILL)

        on_dask = sweep.run_sweep(spec, tmp_path / "dask", scheduler=cluster.scheduler_address,
                                  progress=kill_one)
    assert killed and killed[0] < len(here)  # with chunks still to run
    np.testing.assert_array_equal(plain(here), plain(on_dask))


THEOREM2 = """
base = "paper"
trials = 3
chunk = 5
seed = 7
metric = "converged"
[set.simulation]
duration = 30.0
[set.supervisor]
enabled = true
[uncertainty]
keys = ["nominal.fx_error", "nominal.width_error", "estimator.velocity_scale"]
[[axis]]
key = "controller.rho"
scale = [1.0, 4.0]
[[axis]]
key = "uncertainty.level"
values = [0.0, 0.3]
"""


def test_uncertainty_draws_and_outcomes_against_scenarios_built_by_hand(tmp_path: Path) -> None:
    # The oracle: each trial's scenario built with dataclasses.replace from draws made one
    # trial after another (a stream per level, the same at every gain), its outcome taken by
    # hand from the last 15 s.
    import dataclasses

    from tiltrack.control.modes import MODE_TRACKING
    from tiltrack.scenario import load_builtin
    from tiltrack.sim.engine import simulate_batch

    path = tmp_path / "t2.toml"
    path.write_text(THEOREM2)
    spec = sweep.load_spec(path, _resolve)
    rows = sweep.run_sweep(spec, tmp_path / "out", in_process=True)
    paper = load_builtin("paper")
    base = dataclasses.replace(
        paper, simulation=dataclasses.replace(paper.simulation, duration=30.0),
        supervisor=dataclasses.replace(paper.supervisor, enabled=True))
    scenarios, draws = [], []
    for scale in (1.0, 4.0):
        for li, level in enumerate((0.0, 0.3)):
            rng = np.random.default_rng(np.random.SeedSequence([7, li]))
            for _ in range(3):
                fx, width, velocity = rng.uniform(-level, level, 3)
                draws.append((fx, width, velocity))
                scenarios.append(dataclasses.replace(
                    base, controller=dataclasses.replace(base.controller, rho=tuple(
                        scale * r for r in base.controller.rho)),
                    nominal=dataclasses.replace(base.nominal, fx_error=fx, width_error=width),
                    estimator=dataclasses.replace(base.estimator, velocity_scale=1.0 + velocity)))
    np.testing.assert_array_equal(np.stack([rows[k] for k in spec.uncertainty], axis=1),
                                  np.array(draws))
    assert np.array_equal(plain(rows[:6])[:, 2:5], plain(rows[6:])[:, 2:5])  # same at each gain
    assert np.all(rows["nominal.fx_error"][:3] == 0.0) and np.all(
        np.abs(rows["nominal.fx_error"][3:6]) <= 0.3)
    batch = simulate_batch(scenarios)
    for k in range(len(scenarios)):
        r = batch.trial(k)
        tail = r["t"] >= r["t"][-1] - 15.0
        worst = np.max(np.abs(r.errors[tail]))
        lost = not np.all(r["mode"][tail] == MODE_TRACKING) or worst > 100.0
        assert rows["tail_offset_px"][k] == worst
        assert (rows["converged"][k], rows["lost"][k]) == (float(worst < 1.0 and not lost),
                                                           float(lost))
    # Exact parameters converge; 30 % errors leave an offset, smaller at four times the gain.
    assert np.all(rows["converged"][[0, 1, 2, 6, 7, 8]] == 1.0)
    assert np.all(rows["tail_offset_px"][9:] < rows["tail_offset_px"][3:6])


def test_the_shipped_theorem2_spec_gives_the_robustness_map(tmp_path: Path) -> None:
    # `tiltrack sweep theorem2_map` writes the trials whose classes make the map of
    # `tiltrack robustness` (theorem2_study runs the same spec).
    import csv

    from tiltrack.experiments.theorem2 import robustness_map
    from tiltrack.scenario import load_builtin

    assert main(["sweep", "theorem2_map", "--out", str(tmp_path), "--in-process"]) == 0
    with open(tmp_path / "trials.csv", newline="") as f:
        table = list(csv.DictReader(f))
    spec = sweep.load_spec(sweep.shipped_spec("theorem2_map"), load_builtin)
    expected = robustness_map(spec)
    assert len(table) == 5 * 6 * 8
    for gi, scale in enumerate(expected.gain_scales):
        for li, level in enumerate(expected.levels):
            cell = [r for r in table if float(r["controller.rho"]) == scale
                    and float(r["uncertainty.level"]) == level]
            assert len(cell) == 8
            converged = np.mean([float(r["converged"]) for r in cell])
            lost = np.mean([float(r["lost"]) for r in cell])
            np.testing.assert_allclose(expected.fractions[gi, li], (converged, 1 - converged
                                                                   - lost, lost))
            assert expected.median_offset_px[gi, li] == pytest.approx(  # CSV: 9 digits
                np.median([float(r["tail_offset_px"]) for r in cell]), rel=1e-8)


def test_a_sweep_refuses_the_chunks_of_another_spec(tmp_path: Path) -> None:
    spec = sweep.load_spec(write_spec(tmp_path), _resolve)
    sweep.run_sweep(spec, tmp_path / "out", in_process=True)
    other = sweep.load_spec(write_spec(tmp_path / "b", chunk=5), _resolve)
    with pytest.raises(ParameterError, match="holds the chunks of another spec"):
        sweep.run_sweep(other, tmp_path / "out", in_process=True)


@pytest.mark.parametrize(("change", "reason"), [
    ('[[axis]]\nkey = "uncertainty.level"\nvalues = [0.1]\n',
     "sweep.axis[2].key: must be an [uncertainty] table's keys with its level axis"),
    ('[uncertainty]\nkeys = ["controller.rho"]\n',
     "sweep.uncertainty.keys: must be distinct keys of numbers outside [simulation]"),
    ('[uncertainty]\nkeys = ["nominal.fx_error"]\nlevel = 1.5\n',
     "sweep.uncertainty.level: must be a number in [0, 1]"),
    ('[uncertainty]\nkeys = ["sensing.noise_px"]\nlevel = 0.6\n',
     "with errors (-0.6,): sensing.noise_px: must be in [0, 50] px (got -0.09"),
    ('[set.controller]\nbeta = [1.0]\n', "sweep.set: controller.beta"),
])
def test_bad_uncertainty_and_set_tables_are_one_line(tmp_path: Path, change: str,
                                                      reason: str) -> None:
    spec = write_spec(tmp_path, spec=SPEC + change)
    with pytest.raises(ParameterError) as info:
        sweep.load_spec(spec, _resolve)
    assert reason in str(info.value) and "\n" not in str(info.value)


def test_a_sweep_on_a_separate_scheduler_and_worker_is_the_sweep_in_process(
        tmp_path: Path) -> None:
    # `--scheduler ADDRESS`: a scheduler and a worker started as their own processes (the
    # `dask` command), on loopback, as on a cluster; the CLI submits to it.
    require_extra("dask.distributed")
    import csv

    from tests.dask_cluster import scheduler_and_worker

    spec = write_spec(tmp_path / "spec")
    with scheduler_and_worker(tmp_path) as address:
        assert main(["sweep", str(spec), "--out", str(tmp_path / "remote"), "--scheduler",
                     address]) == 0
    assert main(["sweep", str(spec), "--out", str(tmp_path / "here"), "--in-process"]) == 0
    tables = [(tmp_path / d / "trials.csv").read_text() for d in ("remote", "here")]
    assert tables[0] == tables[1] and len(list(csv.DictReader(tables[0].splitlines()))) == 18


PHYSICS_SPEC = """
base = "base.toml"
trials = 2
chunk = 3
[[axis]]
key = "world.friction"
values = [0.05, 1.0]
[[axis]]
key = "world.wheel_gain"
values = [0.01, 0.05]
"""


def test_a_sweep_over_the_physics_worlds_keys_on_dask_is_the_sweep_in_process(
        tmp_path: Path) -> None:
    # `world.*` keys as axes, on a base in MuJoCo (the physics extra): the same numbers on a
    # local Dask cluster as in process, and the floor and the motors change them.
    require_extra("mujoco")
    require_extra("dask.distributed")
    folder = tmp_path / "spec"
    path = write_spec(folder, spec=PHYSICS_SPEC)
    (folder / "base.toml").write_text(BASE + '[world]\nengine = "mujoco"\n')
    spec = sweep.load_spec(path, _resolve)
    here = sweep.run_sweep(spec, tmp_path / "here", in_process=True)
    on_dask = sweep.run_sweep(spec, tmp_path / "dask", workers=2)
    np.testing.assert_array_equal(plain(here), plain(on_dask))
    errors = here["rms_error_px"].reshape(4, 2)  # (points, trials)
    assert len({round(float(e), 9) for e in errors[:, 0]}) == 4
