"""The remote console's speed on loopback, with its page open in a headless Chromium.

    python benchmarks/bench_console.py [--seconds S] [--json FILE]

For a 640 x 480 and a 320 x 240 camera: a 30 Hz `straight` run through the blob detector's
rendered frames, paced at real time (`PacedOperator`), its console served on loopback and its
page open in Debian's chromium (tests/browser.py; `make test` installs it). Reports:
- the latency from a frame being rendered to it being painted on the page (the frame carries
  its render time; the page takes the time in the next animation frame after drawing it),
  median, 95th percentile and largest, over the frames after the first second;
- the frames painted per second;
- the console's cost to the loop: the loop's busy time per step (`PacedOperator.busy_s`: the
  plant, camera, detector and controller, not the pacing's wait) with the console serving the
  page, against the baseline measured in the same run: the same paced run with no server, no
  page and no frames encoded. Runs alternate (baseline, console, ...: --pairs pairs) and the
  ratio is of the medians of the steps' busy times, pooled over the pairs (the median: a
  scheduler's hiccup on a loaded machine moves the mean of one run by more than the console).
Needs the console and vision extras, selenium and Chromium.
"""

import argparse
import dataclasses
import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests' browser

from tests.browser import chromium, wait_for

from tiltrack.cli import _with_vision
from tiltrack.console.frames import ConsoleFrames
from tiltrack.console.operator import ConsoleOperator
from tiltrack.console.server import ConsoleHub, PacedOperator, serve
from tiltrack.params import Scenario
from tiltrack.scenario import load_builtin
from tiltrack.sim.loop import run_loop
from tiltrack.vision.camera import RenderedCamera, camera_seed


def scenario_at(width: int, seconds: float) -> Scenario:
    """`straight` through the blob detector, its camera scaled to `width` px wide."""
    base = _with_vision(load_builtin("straight"), "blob")
    scale = width / base.camera.image_width
    c = base.camera
    camera = dataclasses.replace(c, image_width=width, image_height=round(c.image_height * scale),
                                 fx=c.fx * scale, fy=c.fy * scale, cx=c.cx * scale,
                                 cy=c.cy * scale)
    controller = dataclasses.replace(base.controller, desired=tuple(
        v * scale for v in base.controller.desired))
    return dataclasses.replace(base, camera=camera, controller=controller,
                               simulation=dataclasses.replace(base.simulation, duration=seconds))


def paced_run(scenario: Scenario, driver: Any | None) -> dict[str, Any]:
    """One paced run; with `driver`, its console served and the page open in it."""
    hub = ConsoleHub(ConsoleOperator(scenario), None)
    pacer = PacedOperator(hub, keep_busy=True)
    frames = ConsoleFrames(hub, scenario) if driver is not None else None
    camera = RenderedCamera(scenario, camera_seed(scenario, 0), frames)
    served = serve(hub) if driver is not None else None
    out: dict[str, Any] = {}
    try:
        if driver is not None and served is not None:
            driver.get(f"http://{served.address}/?role=viewer")
            wait_for(driver, "return document.getElementById('role').textContent === 'viewer'")
        loop = threading.Thread(target=lambda: run_loop([scenario], None, {0: camera},
                                                        controller=pacer))
        loop.start()
        if driver is not None:
            time.sleep(1.0)  # the start-up's frames are left out
            skip, (f0, w0) = driver.execute_script(
                "return [window.tiltrack.latencies.length, "
                "[window.tiltrack.frames, performance.now()]]")
        loop.join()
        if driver is not None:
            f1, w1, latencies = driver.execute_script(
                "return [window.tiltrack.frames, performance.now(), window.tiltrack.latencies]")
            late = np.asarray(latencies[skip:], float)
            out["fps"] = (f1 - f0) / ((w1 - w0) / 1000.0)
            out["latency_ms"] = {"median": float(np.median(late)),
                                 "p95": float(np.percentile(late, 95)), "max": float(late.max()),
                                 "frames": int(late.size)}
    finally:
        if frames is not None:
            frames.close()
        if served is not None:
            served.stop()
    busy = np.asarray(pacer.busy_s)
    out["busy_ms"] = busy * 1e3
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="each run's length [s]")
    parser.add_argument("--pairs", type=int, default=3, help="baseline and console runs")
    parser.add_argument("--widths", type=int, nargs="+", default=[640, 320],
                        help="the camera's widths [px] (4:3)")
    parser.add_argument("--json", type=Path, help="write the figures here too")
    parser.add_argument("--niceness", type=int, default=19,
                        help="Chromium's niceness (19: lowest priority, standing for the remote "
                        "computer; 0: the same as the loop's)")
    args = parser.parse_args()
    report: dict[str, Any] = {}
    with chromium(niceness=args.niceness) as driver:
        for width in args.widths:
            scenario = scenario_at(width, args.seconds)
            runs = [paced_run(scenario, None if k % 2 == 0 else driver)
                    for k in range(2 * args.pairs)]
            medians = [float(np.median(r["busy_ms"])) for r in runs]
            pairs = [medians[k + 1] / medians[k] for k in range(0, len(runs), 2)]
            pooled = [np.concatenate([r.pop("busy_ms") for r in runs[k::2]]) for k in (0, 1)]
            base, with_console = (float(np.median(p)) for p in pooled)
            size = f"{width}x{scenario.camera.image_height}"
            report[size] = {"console_runs": runs[1::2], "busy_ms_baseline": base,
                            "busy_ms_console": with_console,
                            "busy_ms_mean": [float(p.mean()) for p in pooled],
                            "cost_ratio": with_console / base, "pair_ratios": pairs}
            for k, r in enumerate(runs[1::2]):
                lat = r["latency_ms"]
                print(f"{size} console run {k + 1}: frame to paint median {lat['median']:.1f} ms, "
                      f"p95 {lat['p95']:.1f} ms, max {lat['max']:.1f} ms over {lat['frames']} "
                      f"frames; {r['fps']:.1f} fps painted")
            print(f"{size}: loop busy per step (median) {base:.3f} ms without the console, "
                  f"{with_console:.3f} ms with it: ratio {with_console / base:.3f} (means "
                  f"{pooled[0].mean():.3f} and {pooled[1].mean():.3f} ms); pair by pair "
                  f"{' '.join(f'{r:.3f}' for r in pairs)}")
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
