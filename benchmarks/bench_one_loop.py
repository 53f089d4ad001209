"""The one compiled loop's speed, each rate with its ratio to the numpy per-step reference of
the same step (tests/oracle: the loop it was ported from), measured in the same run.

    python benchmarks/bench_one_loop.py [--json FILE] [--quick]

Rows (the table of issue 10): 'noisy', one trial with its trace; 'noisy', a batch of 1024
trials keeping metrics only; 'paper', one trial; the ideal batch of 4096 trials (metrics only).
The numpy reference runs fewer steps (its rate does not depend on the run's length), and holds
the tracker without issue 16's additions (`legacy_tracking`): each row also gives the compiled
loop with them off, so that their cost is a ratio measured in the same run. Then the
cold compile of everything and the warm start of `tiltrack run noisy`, each in a fresh process
(the cold one with an empty kernel cache, `TILTRACK_KERNEL_CACHE`), and the time and peak
memory of 10,000 'noisy' trials of 120 s keeping metrics only. Each `time_*` function returns
(work items, seconds).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests' numpy oracle

from tests.oracle import numpy_loop

import _timing as timing
from tiltrack.params import Scenario
from tiltrack.scenario import legacy_tracking, load_builtin
from tiltrack.sim.loop import run_loop


def _short(scenario: Scenario, duration: float) -> Scenario:
    return dataclasses.replace(scenario, simulation=dataclasses.replace(scenario.simulation,
                                                                        duration=duration))


def time_compiled(scenario: Scenario, trials: int, trace: bool, repeats: int
                  ) -> tuple[int, float]:
    batch = [scenario] * trials
    run_loop(batch[:1], 1 if trace else None)  # compiled (or loaded) outside the timing
    return timing.best_of(lambda: trials * scenario.simulation.n_steps * int(
        run_loop(batch, 1 if trace else None)[1].shape[0] == trials), repeats)


def time_numpy(scenario: Scenario, trials: int, trace: bool) -> tuple[int, float]:
    batch = [scenario] * trials
    numpy_loop.run_loop(batch[:1], 1)  # its compiled helpers (the target's path) outside
    return timing.best_of(lambda: trials * scenario.simulation.n_steps * int(
        numpy_loop.run_loop(batch, 1 if trace else None)[1].shape[0] == trials), 1)


_MEMORY = """
import resource, time
from tiltrack.scenario import load_builtin
from tiltrack.sim import simulate_batch
s = load_builtin("noisy")
start = time.perf_counter()
simulate_batch([s] * 10_000, record_stride=None)
print(time.perf_counter() - start, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
"""


def time_big_batch() -> tuple[float, float]:
    """(seconds, peak resident MB) of 10,000 'noisy' trials of 120 s, metrics only, in a fresh
    process (compiled kernels loaded from the cache)."""
    done = subprocess.run([sys.executable, "-c", _MEMORY], check=True, capture_output=True,
                          text=True)
    seconds, megabytes = (float(v) for v in done.stdout.split())
    return seconds, megabytes


def time_fresh_process(args: list[str], cache: str) -> tuple[int, float]:
    env = dict(os.environ, TILTRACK_KERNEL_CACHE=cache)
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "tiltrack.cli", *args, "--out", out], env=env,
                       check=True, capture_output=True)
        return 1, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", help="also write the results to this file")
    parser.add_argument("--quick", action="store_true", help="smaller batches, fewer repeats")
    args = parser.parse_args()
    quick = args.quick
    noisy, paper = load_builtin("noisy"), load_builtin("paper")
    rows = [
        ("noisy, one trial, with its trace", noisy, 1, True, 3),
        ("noisy, batch of 1024, metrics only", noisy, 128 if quick else 1024, False, 1),
        ("paper, one trial", paper, 1, True, 3),
        ("ideal batch of 4096 (paper), metrics only", paper, 512 if quick else 4096, False, 1),
    ]
    results: dict[str, float] = {}
    for label, scenario, trials, trace, repeats in rows:
        items, seconds = time_compiled(scenario, trials, trace, repeats)
        rate = items / seconds
        old_items, old_seconds = time_compiled(legacy_tracking(scenario), trials, trace, repeats)
        legacy = old_items / old_seconds
        ref_items, ref_seconds = time_numpy(legacy_tracking(_short(scenario, 2.0)),
                                            min(trials, 256), trace)
        ref = ref_items / ref_seconds
        key = label.split(",")[0].replace(" ", "_") + f"_{trials}_{'trace' if trace else 'metrics'}"
        results[key] = rate
        results[key + "_legacy"] = legacy
        results[key + "_numpy"] = ref
        print(f"{label}: {rate / 1e6:.2f} M trial-steps/s (x{rate / legacy:.2f} the tracker "
              f"without issue 16's additions, {legacy / 1e6:.2f} M); numpy reference "
              f"{ref / 1e3:.1f} k (x{rate / ref:,.0f})")
    if not quick:
        seconds, megabytes = time_big_batch()
        results["big_batch_s"], results["big_batch_peak_mb"] = seconds, megabytes
        print(f"10,000 'noisy' trials of 120 s, metrics only: {seconds:.1f} s, peak memory "
              f"{megabytes:.0f} MB")
    with tempfile.TemporaryDirectory() as cache:
        _, cold = time_fresh_process(["run", "noisy"], cache)
        _, warm = time_fresh_process(["run", "noisy"], cache)
    results["cold_start_s"], results["warm_start_s"] = cold, warm
    print(f"`tiltrack run noisy` in a fresh process: cold (empty kernel cache, compiles "
          f"everything it runs) {cold:.1f} s, warm {warm:.2f} s")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
