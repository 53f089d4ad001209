"""Candidate evaluations a second of `tiltrack tune`, in process and on a 2-worker Dask
`LocalCluster`, in one run.

    python benchmarks/bench_tuning.py [--json FILE] [--spec NAME] [--trials N] [--rounds N]

The shipped spec (default `tsai_song_tuning`: eq. 12 on the suite's tuning scenario, two seeds a
candidate, batches of 16, 8 to a Dask task) with its budget set to `--trials`, run as `tiltrack
tune` runs it: in process, then on a fresh `LocalCluster` of two workers (its start included,
and its workers' first load of the kernels from the cache), alternating, each round into a new
study. Reports the best round's candidates a second for each, and Dask's overhead against the
in-process rate on this machine's cores.
"""

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

from tiltrack.cli import _tuning_resolve
from tiltrack.experiments import tuning


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path, help="also write the figures as JSON")
    parser.add_argument("--spec", default="tsai_song_tuning", help="a shipped spec")
    parser.add_argument("--trials", type=int, default=192, help="candidates a study")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds")
    args = parser.parse_args()
    spec = dataclasses.replace(tuning.load_spec(tuning.shipped_spec(args.spec), _tuning_resolve),
                               trials=args.trials)
    tuning.score(spec, [tuning.default_values(spec) or {}])  # the kernels compiled and loaded
    times: dict[str, list[float]] = {"in_process_s": [], "local_cluster_2_s": []}
    with tempfile.TemporaryDirectory() as folder:
        for k in range(args.rounds):
            for name, options in (("in_process_s", {"in_process": True}),
                                  ("local_cluster_2_s", {"workers": 2})):
                start = time.perf_counter()
                tuning.run_tuning(spec, Path(folder) / f"{name}-{k}", **options)  # type: ignore[arg-type]
                times[name].append(time.perf_counter() - start)
    best = {name: min(values) for name, values in times.items()}
    rates = {name.replace("_s", "_per_s"): spec.trials / s for name, s in best.items()}
    figures = {"spec": spec.name, "candidates": spec.trials, "batch": spec.batch,
               "per_task": spec.per_task, **best, **rates,
               "dask_over_in_process": best["local_cluster_2_s"] / best["in_process_s"],
               "rounds": times}
    print(f"{spec.name}: {spec.trials} candidates ({spec.seeds} seeds each, batches of "
          f"{spec.batch}, {spec.per_task} to a task), best of {args.rounds} alternating rounds:")
    print(f"  in process: {rates['in_process_per_s']:.1f} candidates/s")
    print(f"  LocalCluster, 2 workers: {rates['local_cluster_2_per_s']:.1f} candidates/s "
          f"(x{1 / figures['dask_over_in_process']:.2f} the in-process rate, its start "
          "included)")
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
