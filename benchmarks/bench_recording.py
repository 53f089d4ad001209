"""The cost of recording a run as MCAP (`run --mcap`), per control step.

    python benchmarks/bench_recording.py [--json FILE] [--seconds S]

On the `noisy` scenario without frames: the simulation alone (the baseline, measured in the
same run), then building the run's messages (every topic of `RUN_TOPICS`), then serialising and
writing them. Reports each per step, and the recording's cost against the simulation's. Needs
the recording extra.
"""

import argparse
import dataclasses
import json
import tempfile
from pathlib import Path

import _timing as timing
from tiltrack.recording.mcap_file import write_mcap
from tiltrack.recording.run import RUN_TOPICS, run_messages
from tiltrack.scenario import load_builtin
from tiltrack.sim import simulate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path, help="also write the figures as JSON")
    parser.add_argument("--seconds", type=float, default=120.0, help="robot time [s]")
    args = parser.parse_args()
    base = load_builtin("noisy")
    scenario = dataclasses.replace(base, simulation=dataclasses.replace(
        base.simulation, duration=args.seconds))
    simulate(scenario)  # the kernels compiled and loaded
    results = []

    def run() -> int:
        results.append(simulate(scenario))
        return len(results[-1].trace)

    steps, simulation_s = timing.best_of(run, 3)
    result = results[-1]
    messages: list[tuple[int, str, object]] = []

    def build() -> int:
        messages[:] = list(run_messages(result))
        return len(messages)

    count, build_s = timing.best_of(build, 3)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "run.mcap"

        def write() -> int:
            write_mcap(path, RUN_TOPICS, messages)
            return count

        _, write_s = timing.best_of(write, 3)
        size = path.stat().st_size
    per_step = {name: 1e3 * seconds / steps for name, seconds in
                (("simulation_ms", simulation_s), ("build_ms", build_s), ("write_ms", write_s))}
    figures = {"steps": steps, "messages": count, "file_bytes": size, **per_step,
               "recording_ms": per_step["build_ms"] + per_step["write_ms"],
               "recording_vs_simulation": (build_s + write_s) / simulation_s}
    print(f"noisy, {args.seconds:g} s, {steps} steps, {count} messages, {size / 1e6:.2f} MB")
    print(f"  simulation {per_step['simulation_ms']:.4f} ms a step (the baseline)")
    print(f"  messages built {per_step['build_ms']:.3f} ms a step, serialised and written "
          f"{per_step['write_ms']:.3f} ms a step: {figures['recording_ms']:.3f} ms a step, "
          f"{figures['recording_vs_simulation']:.0f} times the simulation's")
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
