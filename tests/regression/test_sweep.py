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
    np.testing.assert_array_equal(a, b)
    # The trials differ (their faults and the points), each trial's faults its own.
    assert len({tuple(r[2:4]) for r in a}) == len(a)
    assert np.array_equal(a[:, 0], np.arange(18)) and np.array_equal(a[:, 1], np.repeat(
        np.arange(6), 3))


def test_a_sweep_on_a_local_dask_cluster_is_the_sweep_in_process(tmp_path: Path) -> None:
    require_extra("dask.distributed")
    spec = sweep.load_spec(write_spec(tmp_path), _resolve)
    here = sweep.run_sweep(spec, tmp_path / "here", in_process=True)
    on_dask = sweep.run_sweep(spec, tmp_path / "dask", workers=2)
    np.testing.assert_array_equal(here, on_dask)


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
    np.testing.assert_array_equal(resumed, whole)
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
    np.testing.assert_array_equal(here, on_dask)
