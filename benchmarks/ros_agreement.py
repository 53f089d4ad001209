"""The figures of the README's ROS 2 table: how far runs over DDS are from the pure simulation.

    python benchmarks/ros_agreement.py     (from the repository root; needs the ros and vision
                                            extras)

Runs the same node pairs as `tests/ros/test_nodes.py` (lock step, paced at 2x real time, through
pixels) and prints the largest feature difference from the pure simulation, the wall time and
the simulator's own report; the tests assert the bounds, this prints the measured values.
"""

import dataclasses
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.ros.test_nodes import features, pure_trace, run_pair

from tiltrack.control.settings import belief_scenario
from tiltrack.scenario import load_builtin
from tiltrack.sim.loop import run_loop

RUNS = [("lock step", ["--lockstep"], 40.0, ()),
        ("2x real time", ["--rate-factor", "2"], 12.0, ()),
        ("through pixels", ["--lockstep", "--vision", "blob", "--image"], 10.0,
         ("--detector", "blob"))]


def pure_through_pixels(duration: float) -> np.ndarray:
    paper = load_builtin("paper")
    scenario = dataclasses.replace(
        paper, simulation=dataclasses.replace(paper.simulation, duration=duration),
        vision=dataclasses.replace(paper.vision, detector="blob"),
        estimator=belief_scenario(paper).estimator)
    return run_loop([scenario], 1)[0][0]


def main() -> None:
    for name, args, duration, controller_args in RUNS:
        folder = Path(tempfile.mkdtemp())
        start = time.monotonic()
        ros = run_pair(folder, args, duration, 300, controller_args)
        wall = time.monotonic() - start
        pure = pure_through_pixels(duration) if "--image" in args else pure_trace(duration)
        errors = np.array([0.0, 0.0, 35.0]) - features(ros)
        tail = ros[:, 0] >= duration - 10
        print(f"{name}: {duration:g} s simulated, {wall:.1f} s wall with start-up; largest "
              f"feature difference from the pure run {np.abs(features(ros) - features(pure)).max():.2g}"
              f" px; max |error| over the last 10 s "
              f"{np.array2string(np.abs(errors[tail]).max(axis=0), precision=3)} px")
        print("  " + (folder / "sim.log").read_text().strip().splitlines()[-1])


if __name__ == "__main__":
    main()
