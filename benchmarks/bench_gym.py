"""Env-steps a second of ``tiltrack/Track-v0``, random actions, in one run.

    python benchmarks/bench_gym.py [--envs N] [--steps K] [--sync N] [--json FILE]

- the vector environment (``gymnasium.make_vec(..., num_envs=N)``: every trial in one compiled
  call a half-step, the next-step autoreset included), on `paper` (no sensing faults) and on
  `noisy` (a new episode draws 120 s of faults: drops, noise, outliers);
- the single environment (``gymnasium.make``), one robot, on `noisy`;
- Gymnasium's `SyncVectorEnv` of `--sync` copies of the single environment, stepped alike.

Each is stepped with the same seeded random actions after a few steps of warm-up (the kernels
loaded); the rates are env-steps (one robot, one control period) a second, and the ratios are
measured in this run. Random actions lose the target often: the resets are counted and are part
of the rate.
"""

import argparse
import json
import time
from pathlib import Path

import gymnasium
import numpy as np

import tiltrack.gym  # noqa: F401  (registers tiltrack/Track-v0)


def _rate(env: object, actions: np.ndarray, warm: int) -> tuple[float, int]:
    env.reset(seed=0)  # type: ignore[attr-defined]
    for a in actions[:warm]:
        env.step(a)  # type: ignore[attr-defined]
    ended = 0
    start = time.perf_counter()
    for a in actions[warm:]:
        out = env.step(a)  # type: ignore[attr-defined]
        ended += int(np.sum(np.logical_or(out[2], out[3])))
    seconds = time.perf_counter() - start
    count = int(np.prod(actions[warm:].shape[:-1]))
    return count / seconds, ended


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--envs", type=int, default=1024)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--sync", type=int, default=64)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    figures: dict[str, float] = {}
    actions = rng.uniform(-1, 1, (args.steps, args.envs, 3))
    for name in ("paper", "noisy"):
        vector = gymnasium.make_vec("tiltrack/Track-v0", num_envs=args.envs, scenario=name)
        figures[f"vector_{name}_per_s"], ended = _rate(vector, actions, 20)
        figures[f"vector_{name}_resets_per_step"] = ended / (args.steps - 20)
    single = gymnasium.make("tiltrack/Track-v0", scenario="noisy")
    singles = rng.uniform(-1, 1, (args.steps * 10, 3))

    def single_rate() -> float:
        single.reset(seed=0)
        start, count = time.perf_counter(), 0
        for a in singles:
            _, _, terminated, truncated, _ = single.step(a)
            count += 1
            if terminated or truncated:
                single.reset()
        return count / (time.perf_counter() - start)

    single_rate()
    figures["single_per_s"] = single_rate()
    sync = gymnasium.vector.SyncVectorEnv(
        [lambda: gymnasium.make("tiltrack/Track-v0", scenario="noisy")] * args.sync)
    figures["sync_per_s"], _ = _rate(sync, rng.uniform(-1, 1, (60, args.sync, 3)), 10)
    figures["vector_over_single"] = figures["vector_noisy_per_s"] / figures["single_per_s"]
    figures["vector_over_sync"] = figures["vector_noisy_per_s"] / figures["sync_per_s"]
    figures["noisy_over_paper"] = figures["vector_noisy_per_s"] / figures["vector_paper_per_s"]
    for name in ("paper", "noisy"):
        print(f"vector, {args.envs} envs, {name}: {figures[f'vector_{name}_per_s'] / 1e6:.3f} "
              f"M env-steps/s ({figures[f'vector_{name}_resets_per_step']:.1f} resets a step)")
    print(f"single, noisy: {figures['single_per_s']:.0f} env-steps/s "
          f"(the vector one x{figures['vector_over_single']:.0f})")
    print(f"SyncVectorEnv of {args.sync} singles: {figures['sync_per_s']:.0f} env-steps/s "
          f"(the vector one x{figures['vector_over_sync']:.0f})")
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
