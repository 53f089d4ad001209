"""The remote console's speed on loopback, with its page open in a headless Chromium.

    python benchmarks/bench_console.py [--seconds S] [--pairs N] [--widths W ...] [--json FILE]

For a 640 x 480 and a 320 x 240 camera: a 30 Hz `straight` run through the blob detector's
rendered frames, paced at real time (`PacedOperator`), its console served on loopback from its
own process (`ConsoleProcess`, as `tiltrack run --console` serves it) and its page open in
Debian's chromium (tests/browser.py; `make test` installs it). Reports:
- the latency from a frame being rendered to it being painted on the page (the frame carries
  its render time; the page takes the time in the next animation frame after drawing it),
  median, 95th percentile and largest, over the frames after each run's first second;
- the frames painted per second (the least and the most of the runs);
- the console's cost to the loop: the loop's busy time per step (`PacedOperator.busy_s`: the
  plant, camera, detector and controller, not the pacing's wait) with the console serving the
  page, against the baseline measured in the same run: the same paced run with no console at
  all (no process, no page, no state made, no frame handed over). Short runs in the order
  ABBA ABBA ... (--pairs pairs): this machine's speed drifts by a fifth over minutes, more
  than the console's cost. Given: the ratio of the medians of the steps' busy times pooled
  over the runs, and the median of the pairs' ratios with its 95 % bootstrap interval (the
  median: a scheduler's hiccup on a loaded machine moves the mean of a run by more than the
  console).
Needs the console and vision extras, selenium and Chromium.
"""

import argparse
import dataclasses
import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests' browser

from tests.browser import chromium, wait_for

from tiltrack.cli import _with_vision
from tiltrack.console.operator import ConsoleOperator
from tiltrack.console.process import ConsoleProcess
from tiltrack.console.server import PacedOperator
from tiltrack.params import Scenario
from tiltrack.scenario import load_builtin
from tiltrack.sim.loop import run_loop
from tiltrack.vision.camera import RenderedCamera, camera_seed

SKIP_STEPS = 15  # each run's first half second: its start-up (the JIT's caches, the page's)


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


class NoConsole:
    """The baseline's `StatePublisher`: a paced run with no console at all (no state made)."""

    def __init__(self, operator: ConsoleOperator) -> None:
        self.operator = operator

    def publish_step(self, t: float, record: Any) -> None:
        pass

    def hand_over(self) -> None:
        pass


# A page elsewhere: a WebSocket client in a process of its own that takes every message and
# decodes nothing; it gives the latency from a frame's render to its arrival [ms].
SOCKET_CLIENT = """
import json, sys, time
from websockets.sync.client import connect
from tiltrack.console.server import FRAME_HEADER
arrived = []
with connect(sys.argv[1], max_size=None) as ws:
    print("open", flush=True)
    try:
        while True:
            message = ws.recv(timeout=60)
            if isinstance(message, bytes):
                arrived.append((time.time() * 1000.0,
                               FRAME_HEADER.unpack(message[:FRAME_HEADER.size])[0]))
    except Exception:
        pass
print(json.dumps(arrived))
"""


def paced_run(scenario: Scenario, client: Any | None, niceness: int = 19) -> dict[str, Any]:
    """One paced run; with a `client` (a Chromium driver, or "socket"), its console served
    (from its own process, as `tiltrack run --console` serves it) and watched by it."""
    operator = ConsoleOperator(scenario)
    console = ConsoleProcess(operator, None) if client is not None else None
    pacer = PacedOperator(console if console is not None else NoConsole(operator),
                          keep_busy=True)
    camera = RenderedCamera(scenario, camera_seed(scenario, 0), console,
                            None if console is None else console.frame_buffer)
    driver = None if client == "socket" else client
    socket = None
    out: dict[str, Any] = {}
    try:
        if driver is not None and console is not None:
            driver.get(f"http://{console.address}/?role=viewer")
            wait_for(driver, "return document.getElementById('role').textContent === 'viewer'")
        if client == "socket" and console is not None:
            socket = subprocess.Popen(["nice", "-n", str(niceness), sys.executable, "-c",
                                       SOCKET_CLIENT,
                                       f"ws://{console.address}/ws?role=viewer"],
                                      stdout=subprocess.PIPE, text=True)
            assert socket.stdout is not None and socket.stdout.readline() == "open\n"
        loop = threading.Thread(target=lambda: run_loop([scenario], None, {0: camera},
                                                        controller=pacer))
        started = time.time()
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
            out["fps"] = (f1 - f0) / ((w1 - w0) / 1000.0)
            out["latency_ms"] = np.asarray(latencies[skip:], float)
    finally:
        if console is not None:
            console.stop()
    if socket is not None:
        stdout, _ = socket.communicate(timeout=30)
        arrived = np.asarray(json.loads(stdout.splitlines()[-1]), float).reshape(-1, 2)
        later = arrived[arrived[:, 0] > (started + 1.0) * 1000.0]
        out["fps"] = (len(later) - 1) / ((later[-1, 0] - later[0, 0]) / 1000.0)
        out["latency_ms"] = later[:, 0] - later[:, 1]
    busy = np.asarray(pacer.busy_s)
    out["busy_ms"] = busy * 1e3
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0, help="each run's length [s]")
    parser.add_argument("--pairs", type=int, default=20, help="baseline and console runs")
    parser.add_argument("--widths", type=int, nargs="+", default=[640, 320],
                        help="the camera's widths [px] (4:3)")
    parser.add_argument("--json", type=Path, help="write the figures here too")
    parser.add_argument("--client", choices=("page", "socket"), default="page",
                        help="what watches: the page in Chromium on this machine, or a "
                        "WebSocket client (a page elsewhere: it takes the messages, decodes "
                        "and paints nothing; latency to arrival)")
    parser.add_argument("--niceness", type=int, default=19,
                        help="Chromium's niceness (19: lowest priority, standing for the remote "
                        "computer; 0: the same as the loop's)")
    args = parser.parse_args()
    report: dict[str, Any] = {}
    rng = np.random.default_rng(0)  # the ratios' bootstrap
    with chromium(niceness=args.niceness) as driver:
        for width in args.widths:
            scenario = scenario_at(width, args.seconds)
            # Baseline and console in the order ABBA ABBA ...: a drift of the machine's speed
            # over minutes (seen here: a fifth) falls on both alike.
            with_page = [k % 4 in (1, 2) for k in range(2 * args.pairs)]
            watcher = driver if args.client == "page" else "socket"
            runs = [paced_run(scenario, watcher if page else None, args.niceness)
                    for page in with_page]
            busy = [r.pop("busy_ms")[SKIP_STEPS:] for r in runs]
            base = [b for b, page in zip(busy, with_page, strict=True) if not page]
            served = [b for b, page in zip(busy, with_page, strict=True) if page]
            pairs = np.array([np.median(c) / np.median(b)
                              for b, c in zip(base, served, strict=True)])
            pooled = [np.concatenate(base), np.concatenate(served)]
            medians = [float(np.median(p)) for p in pooled]
            ratio = medians[1] / medians[0]
            low, high = np.percentile([np.median(rng.choice(pairs, pairs.size))
                                       for _ in range(2000)], [2.5, 97.5])
            consoles = [r for r, page in zip(runs, with_page, strict=True) if page]
            late = np.concatenate([r["latency_ms"] for r in consoles])
            fps = [r["fps"] for r in consoles]
            size = f"{width}x{scenario.camera.image_height}"
            report[size] = {
                "client": args.client,
                "latency_ms": {"median": float(np.median(late)),
                               "p95": float(np.percentile(late, 95)),
                               "max": float(late.max()), "frames": int(late.size)},
                "fps": {"min": float(min(fps)), "median": float(np.median(fps))},
                "busy_ms_baseline": medians[0], "busy_ms_console": medians[1],
                "cost_ratio": ratio, "pair_ratios": pairs.tolist(),
                "pair_ratio_median": float(np.median(pairs)),
                "pair_ratio_median_95": [float(low), float(high)]}
            reach = "paint" if args.client == "page" else "arrival"
            print(f"{size}: frame to {reach} median {np.median(late):.1f} ms, p95 "
                  f"{np.percentile(late, 95):.1f} ms, max {late.max():.1f} ms over {late.size} "
                  f"frames of {len(consoles)} runs; painted {min(fps):.1f} to {max(fps):.1f} fps")
            print(f"{size}: loop busy per step (median) {medians[0]:.3f} ms without the console, "
                  f"{medians[1]:.3f} ms with it: ratio {ratio:.3f}; {pairs.size} pairs' ratios: "
                  f"median {np.median(pairs):.3f} (95 % interval {low:.3f} to {high:.3f}), "
                  f"from {pairs.min():.3f} to {pairs.max():.3f}")
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
