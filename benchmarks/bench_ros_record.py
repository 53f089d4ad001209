"""What `ros controller --record` costs the node's step: box arrival to commands sent, with and
without the recording, alternating in one run.

    python benchmarks/bench_ros_record.py [--json FILE] [--rounds N] [--seconds S]

Each round starts a fresh controller without `--record` (the baseline) and one with it, each fed
boxes, odometry and the tilt joint at 30 Hz for S seconds over loopback DDS (bench_ros's paced
feeder), and reads the node's own latency statistics. Needs the ros and recording extras.
"""

import argparse
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from bench_ros import measure_paced


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path, help="also write the figures as JSON")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    domain = 40 + os.getpid() % 50
    runs: dict[str, list[dict[str, float]]] = {"without": [], "with": []}
    with tempfile.TemporaryDirectory() as folder:
        for k in range(args.rounds):
            for name in ("without", "with"):
                options = ("--record", str(Path(folder) / f"r{k}.mcap")) if name == "with" \
                    else ()
                result = measure_paced(domain, Path(folder), 30.0, args.seconds, options,
                                       f"{name}{k}")
                runs[name].append(result["in_node"])
                print(f"round {k + 1} {name:7s} --record: box to commands median "
                      f"{result['in_node']['median_ms']:.3f} ms, p99 "
                      f"{result['in_node']['p99_ms']:.3f} ms ({result['in_node']['count']} "
                      f"steps)", flush=True)
    figures = {name: {stat: float(np.median([r[stat] for r in rounds]))
                      for stat in ("median_ms", "p99_ms")} for name, rounds in runs.items()}
    figures["ratio_median"] = figures["with"]["median_ms"] / figures["without"]["median_ms"]
    figures["ratio_p99"] = figures["with"]["p99_ms"] / figures["without"]["p99_ms"]
    print(f"median of the rounds: without {figures['without']['median_ms']:.3f} ms median, "
          f"{figures['without']['p99_ms']:.3f} ms p99; with {figures['with']['median_ms']:.3f} "
          f"ms median, {figures['with']['p99_ms']:.3f} ms p99 (x{figures['ratio_median']:.2f}, "
          f"x{figures['ratio_p99']:.2f})")
    if args.json is not None:
        args.json.write_text(json.dumps({"rounds": runs, **figures}, indent=2) + "\n")


if __name__ == "__main__":
    main()
