"""Full-loop speed (a real robot's pipeline: faults, estimator, supervisor, actuators), in one run.

    python benchmarks/bench_full_loop.py [--json FILE]

The full loop is numpy vectorised over trials (a Python loop over steps). Reported: trial-steps
per second for one 'noisy' trial and for batches of them, each batch as a ratio to running its
trials one by one (measured in this run), and the ideal kernel's speed on the same steps as the
reference for what compiling buys. Each `time_*` function returns (work items, seconds).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import dataclasses
import json
from collections.abc import Callable

import _timing as timing
from tiltrack.params import Scenario
from tiltrack.scenario import idealized, load_builtin
from tiltrack.sim import simulate, simulate_batch

REPEATS = 2


def best_of(run: Callable[[], int], repeats: int = REPEATS) -> tuple[int, float]:
    """(work items, best wall time [s]) of `run`, best of `repeats`."""
    return timing.best_of(run, repeats)


def _short(scenario: Scenario, duration: float) -> Scenario:
    return dataclasses.replace(scenario, simulation=dataclasses.replace(scenario.simulation,
                                                                        duration=duration))


def time_one_trial(noisy: Scenario) -> tuple[int, float]:
    return best_of(lambda: len(simulate(noisy)["t"]))


def time_batch(noisy: Scenario, trials: int) -> tuple[int, float]:
    batch = [noisy] * trials
    return best_of(lambda: trials * noisy.simulation.n_steps
                   * int(simulate_batch(batch, record_stride=None).summary.shape[0] == trials))


def time_ideal_kernel(noisy: Scenario) -> tuple[int, float]:
    ideal = idealized(noisy)
    simulate(ideal)  # compile outside the timing
    return best_of(lambda: len(simulate(ideal)["t"]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", help="also write the results to this file")
    args = parser.parse_args()
    noisy = _short(load_builtin("noisy"), 60.0)
    steps, seconds = time_one_trial(noisy)
    one = steps / seconds
    results: dict[str, float] = {"one_trial_steps_per_s": one}
    print(f"full loop, one 'noisy' trial ({steps} steps): {one / 1e3:.1f} k steps/s")
    for trials in (16, 128, 512):
        items, seconds = time_batch(noisy, trials)
        rate = items / seconds
        results[f"batch_{trials}_trial_steps_per_s"] = rate
        print(f"full loop, batch of {trials}: {rate / 1e3:.1f} k trial-steps/s "
              f"(x{rate / one:.0f} over one by one)")
    steps, seconds = time_ideal_kernel(noisy)
    kernel = steps / seconds
    results["ideal_kernel_steps_per_s"] = kernel
    print(f"ideal kernel, same steps: {kernel / 1e6:.2f} M steps/s (x{kernel / one:.0f} over the "
          "full loop's one trial)")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
