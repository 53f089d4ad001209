"""A sweep's rate in-process and on a 2-worker Dask LocalCluster, measured in the same run.

    python benchmarks/bench_sweep.py [--trials N] [--chunk C]

The paper's circle with `noisy`'s faults, 60 s a trial, one point of N trials (the issue's
figure is N = 100,000); it prints trials per second both ways and Dask's overhead as the ratio.
"""

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tiltrack.experiments import sweep
from tiltrack.scenario import load_builtin


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=100_000)
    parser.add_argument("--chunk", type=int, default=256)
    args = parser.parse_args()
    noisy = load_builtin("noisy")
    base = dataclasses.replace(noisy, simulation=dataclasses.replace(noisy.simulation,
                                                                     duration=60.0))
    spec = sweep.SweepSpec(base, (sweep.Axis("sensing.noise_px", values=(0.5,)),),
                           trials=args.trials, chunk=args.chunk)
    sweep.run_chunk(spec, 0, 1)  # the kernels compiled (or loaded) outside the timing
    rates = {}
    for label, kwargs in (("in-process", {"in_process": True}), ("dask, 2 workers", {"workers": 2})):
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            rows = sweep.run_sweep(spec, Path(out), **kwargs)
            seconds = time.perf_counter() - start
        rates[label] = len(rows) / seconds
        print(f"{label}: {len(rows)} trials in {seconds:.1f} s, {rates[label]:.0f} trials/s")
    ratio = rates["dask, 2 workers"] / rates["in-process"]
    print(f"dask / in-process: x{ratio:.2f} (its overhead, where below 1: {1 - ratio:.0%})")


if __name__ == "__main__":
    main()
