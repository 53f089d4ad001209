"""Candidate evaluations a second of `tiltrack tune`, in process and on a 2-worker Dask
`LocalCluster`, in one run.

    python benchmarks/bench_tuning.py [--json FILE] [--spec NAME] [--trials N] [--rounds N]

The shipped spec (default `tsai_song_tuning`: eq. 12 on the suite's tuning scenario, two seeds a
candidate, batches of 16, 8 to a Dask task) with its budget set to `--trials`, each round into a
new study, alternating:
- in process (`--in-process`);
- as `tiltrack tune --workers 2` runs it: a fresh `LocalCluster` of two workers, its start and
  its workers' first load of the kernels included, the batches scored here until it is ready;
- on a `LocalCluster` of two workers started (and its kernels loaded) before the clock starts,
  every batch on the workers: Dask's cost once it is up, as a long study sees it.
Reports the best round's candidates a second for each, and each Dask rate's ratio to the
in-process one on this machine's cores.
"""

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

from dask.distributed import Client, LocalCluster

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
    times: dict[str, list[float]] = {"in_process_s": [], "local_cluster_2_s": [],
                                     "started_cluster_2_s": []}
    with tempfile.TemporaryDirectory() as folder, LocalCluster(
            n_workers=2, threads_per_worker=1, host="127.0.0.1",
            dashboard_address="127.0.0.1:0") as started:
        with Client(started) as client:  # its workers' kernels loaded
            client.run(tuning.score, spec, [tuning.default_values(spec) or {}])
        for k in range(args.rounds):
            for name, options in (("in_process_s", {"in_process": True}),
                                  ("local_cluster_2_s", {"workers": 2}),
                                  ("started_cluster_2_s", {"scheduler": started.scheduler_address,
                                                           "start_here": False})):
                begin = time.perf_counter()
                tuning.run_tuning(spec, Path(folder) / f"{name}-{k}", **options)  # type: ignore[arg-type]
                times[name].append(time.perf_counter() - begin)
    best = {name: min(values) for name, values in times.items()}
    rates = {name.replace("_s", "_per_s"): spec.trials / s for name, s in best.items()}
    figures = {"spec": spec.name, "candidates": spec.trials, "batch": spec.batch,
               "per_task": spec.per_task, **best, **rates,
               "local_cluster_over_in_process": rates["local_cluster_2_per_s"]
               / rates["in_process_per_s"],
               "started_cluster_over_in_process": rates["started_cluster_2_per_s"]
               / rates["in_process_per_s"], "rounds": times}
    print(f"{spec.name}: {spec.trials} candidates ({spec.seeds} seeds each, batches of "
          f"{spec.batch}, {spec.per_task} to a task), best of {args.rounds} alternating rounds:")
    print(f"  in process: {rates['in_process_per_s']:.1f} candidates/s")
    print(f"  a new LocalCluster, 2 workers: {rates['local_cluster_2_per_s']:.1f} candidates/s "
          f"(x{figures['local_cluster_over_in_process']:.2f}, its start included)")
    print(f"  a started LocalCluster, 2 workers: {rates['started_cluster_2_per_s']:.1f} "
          f"candidates/s (x{figures['started_cluster_over_in_process']:.2f})")
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
