"""The MuJoCo world's speed, each figure beside the kinematic loop's in the same run.

    python benchmarks/bench_physics.py [--trials N] [--json FILE]

1. `paper` in MuJoCo with exact features, one core: simulated seconds per wall second, and
   the kinematic loop's (the same scenario, the one loop compiled), with their ratio.
2. `paper` in MuJoCo through 320 x 240 frames rendered offscreen (EGL on Mesa, no GPU) and
   the blob detector, one core: frames per second, beside the kinematic world's own drawn
   frames through the same detector.
3. N trials of the paper's run in MuJoCo (64 by default) in one process, then split over two
   processes (each started afresh, its start counted): the speed-up of two cores over one;
   beside it the kinematic batch on one core.
One core: numba, OpenCV and BLAS are held to one thread each.
"""

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse
import dataclasses
import json
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import _timing as timing
from tiltrack.params import Scenario
from tiltrack.scenario import load_builtin
from tiltrack.sim import simulate, simulate_batch

BATCH_DURATION_S = 120.0  # each trial of the batch rows: the paper's whole run


def _engine(scenario: Scenario, engine: str, **vision: str) -> Scenario:
    return dataclasses.replace(
        scenario, world=dataclasses.replace(scenario.world, engine=engine),
        vision=dataclasses.replace(scenario.vision, **vision))


def _batch(engine: str, first: int, count: int) -> int:
    """`count` trials of the batch from trial `first` (its own seeds), in this process."""
    import cv2

    cv2.setNumThreads(1)
    paper = load_builtin("paper")
    trial = dataclasses.replace(_engine(paper, engine), simulation=dataclasses.replace(
        paper.simulation, duration=BATCH_DURATION_S))
    simulate_batch([trial] * count, record_stride=None, first_trial=first)
    return count


def _spread(engine: str, trials: int, workers: int) -> int:
    share = -(-trials // workers)
    # Spawned, not forked: the loop's kernels already run numba's OpenMP threads here.
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        parts = [pool.submit(_batch, engine, first, min(share, trials - first))
                 for first in range(0, trials, share)]
        return sum(p.result() for p in parts)


def main() -> None:
    import cv2

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=64, help="trials of the batch rows")
    parser.add_argument("--json", help="also write the results to this file")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    paper = load_builtin("paper")
    results: dict[str, float] = {}

    for engine in ("kinematic", "mujoco"):
        scenario = _engine(paper, engine)
        simulate(dataclasses.replace(scenario, simulation=dataclasses.replace(
            scenario.simulation, duration=1.0)))  # compiled, warmed
        steps, seconds = timing.best_of(lambda s=scenario: len(simulate(s)["t"]), 3)
        results[f"exact/{engine}"] = steps * scenario.simulation.dt / seconds
    print(f"1. paper, exact features, one core: MuJoCo {results['exact/mujoco']:.0f}x real "
          f"time, kinematic {results['exact/kinematic']:.0f}x (MuJoCo x"
          f"{results['exact/mujoco'] / results['exact/kinematic']:.3f} of it)")

    for engine in ("kinematic", "mujoco"):
        scenario = _engine(paper, engine, detector="blob")
        scenario = dataclasses.replace(scenario, simulation=dataclasses.replace(
            scenario.simulation, duration=20.0))
        steps, seconds = timing.best_of(lambda s=scenario: len(simulate(s)["t"]), 2)
        results[f"frames/{engine}"] = steps / seconds
    print(f"2. paper, 320 x 240 frames, blob detector, one core: MuJoCo "
          f"{results['frames/mujoco']:.1f} frames/s, kinematic (drawn frames) "
          f"{results['frames/kinematic']:.1f} (MuJoCo x"
          f"{results['frames/mujoco'] / results['frames/kinematic']:.3f} of it)")

    _batch("kinematic", 0, 1)
    kinematic = timing.best_of(lambda: _batch("kinematic", 0, args.trials), 1)[1]
    one = timing.best_of(lambda: _batch("mujoco", 0, args.trials), 1)[1]
    two = timing.best_of(lambda: _spread("mujoco", args.trials, 2), 1)[1]
    results.update({"batch/kinematic/one_core_s": kinematic, "batch/mujoco/one_core_s": one,
                    "batch/mujoco/two_processes_s": two})
    print(f"3. {args.trials} trials of {BATCH_DURATION_S:g} s in MuJoCo: one process "
          f"{one:.2f} s, two processes {two:.2f} s (x{one / two:.2f}, process starts "
          f"included); the kinematic batch on one core {kinematic:.3f} s")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
