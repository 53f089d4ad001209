"""Closed-loop speed: the compiled kernel against a naive per-step numpy loop, in one run.

    python benchmarks/bench_closed_loop.py [--json FILE]

Reports closed-loop steps per second for the paper run (one trial, full trace) and trial-steps
per second for a batch of trials (summaries only), each with its ratio to a per-step numpy loop
over the same math (`tiltrack`'s reference path) measured in this run. Each `time_*` function
returns (work items, seconds), best of several repeats.
"""

import os

# The kernels use no BLAS; idle OpenBLAS threads would only compete with numba's on 2 cores.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import dataclasses
import json
from collections.abc import Callable

import numba
import numpy as np

import _timing as timing
from tiltrack.control.tsai_song import tsai_song_command
from tiltrack.model.kinematics import MOTION_CODES, unicycle_arc
from tiltrack.model.projection import camera_coordinates, features_from_camera
from tiltrack.params import Scenario, Simulation
from tiltrack.scenario import load_builtin
from tiltrack.sim import simulate, simulate_batch
from tiltrack.sim.batch import random_trials
from tiltrack.sim.layout import target_motion

REPEATS = 3


def best_of(run: Callable[[], int], repeats: int = REPEATS) -> tuple[int, float]:
    """(work items, best wall time [s]) of `run`, best of `repeats`."""
    return timing.best_of(run, repeats)


def numpy_loop(scenarios: list[Scenario], n_steps: int) -> np.ndarray:
    """The naive reference: a Python loop over steps, numpy over the trials (a batch axis)."""
    s0 = scenarios[0]
    assert all(s.target.motion == "diff_drive" for s in scenarios)
    cam, ctl, dt = s0.camera, s0.controller, s0.simulation.dt
    z, x, th, phi = (np.array([getattr(s.robot, f) for s in scenarios])
                     for f in ("z", "x", "theta", "tilt"))
    starts, motions = zip(*(target_motion(s.target) for s in scenarios), strict=True)
    tx0, ty0, tz0, th0 = np.stack(starts, axis=1)
    tv, tw = np.stack(motions, axis=1)[:2]
    desired, rates = np.array(ctl.desired), np.array(ctl.rates)
    for k in range(n_steps):
        t = k * dt
        tz, tx, theading = unicycle_arc(tz0, tx0, th0, tv, tw, t)
        vel = np.stack([tv * np.sin(theading), np.zeros_like(tv), tv * np.cos(theading)], -1)
        x_c, y_c, z_c = camera_coordinates(z, x, th, phi, tx, ty0, tz, cam.dy)
        f = np.stack(features_from_camera(x_c, y_c, z_c, cam.fx, cam.fy, s0.target.width), -1)
        out = tsai_song_command(f, phi, th, vel, desired, rates, cam.fx, cam.fy,
                                s0.target.width, cam.dy, ctl.min_si)
        u = out.command
        z, x, th = unicycle_arc(z, x, th, u[:, 0], u[:, 1], dt)
        phi = phi + u[:, 2] * dt
    return np.stack([z, x, th, phi], -1)


def time_numpy_loop_one_trial(paper: Scenario, n_steps: int = 2000) -> tuple[int, float]:
    return best_of(lambda: numpy_loop([paper], n_steps).shape[0] * n_steps)


def time_numpy_loop_batch(trials: list[Scenario], n_steps: int = 200) -> tuple[int, float]:
    return best_of(lambda: numpy_loop(trials, n_steps).shape[0] * n_steps)


def time_paper_run(paper: Scenario, duration: float = 3600.0) -> tuple[int, float]:
    long = dataclasses.replace(paper, simulation=Simulation(duration=duration))
    simulate(long)  # compile (or load the cache) outside the timing
    return best_of(lambda: simulate(long).trace.shape[0])


def time_batch(trials: list[Scenario]) -> tuple[int, float]:
    simulate_batch(trials[:2], record_stride=None)
    n_steps = trials[0].simulation.n_steps
    return best_of(lambda: len(simulate_batch(trials, record_stride=None)) * n_steps)


def check_same_math(paper: Scenario) -> float:
    """Largest state difference between the numpy loop and the kernel after 300 steps."""
    short = dataclasses.replace(paper, simulation=Simulation(duration=10.0))
    kernel = simulate(short)
    reference = numpy_loop([short], 300)[0]
    last = kernel.trace[-1]
    # The kernel's last row holds the state before its last step: step it once more.
    z, x, th = unicycle_arc(last[1], last[2], last[3], last[14], last[15], short.simulation.dt)
    return float(np.max(np.abs(np.array([z, x, th, last[4] + last[16] * short.simulation.dt])
                               - reference)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", help="also write the figures to this JSON file")
    parser.add_argument("--trials", type=int, default=4096, help="batch size (default 4096)")
    args = parser.parse_args()
    paper = load_builtin("paper")
    trials = random_trials(paper, args.trials, seed=1)
    assert MOTION_CODES[paper.target.motion] == 2
    diff = check_same_math(paper)
    rows = {
        "numpy loop, one trial": time_numpy_loop_one_trial(paper),
        "kernel, paper run (one trial, full trace)": time_paper_run(paper),
        f"numpy loop, batch of {len(trials)} (numpy over trials)": time_numpy_loop_batch(trials),
        f"kernel, batch of {len(trials)} x {paper.simulation.n_steps} steps": time_batch(trials),
    }
    rates = {name: items / seconds for name, (items, seconds) in rows.items()}
    names = list(rates)
    print(f"numba {numba.__version__}, numpy {np.__version__}, threads {numba.get_num_threads()}")
    print(f"numpy loop and kernel agree to {diff:.1e} (largest state difference after 300 steps)")
    for name, rate in rates.items():
        print(f"{name:58s} {rate / 1e6:10.3f} M steps/s")
    one = rates[names[1]] / rates[names[0]]
    many = rates[names[3]] / rates[names[2]]
    print(f"speed-up of the kernel over the numpy loop: one run x{one:,.0f}, batch x{many:,.0f}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"steps_per_second": rates, "speedup_one_run": one, "speedup_batch": many,
                       "max_state_difference": diff}, f, indent=2)


if __name__ == "__main__":
    main()
