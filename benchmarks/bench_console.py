"""The remote console's speed on loopback: its frames' latency and rate, its cost to the loop.

    python benchmarks/bench_console.py [--seconds S] [--cost-seconds S] [--segment N]
        [--widths W ...] [--client page|socket] [--niceness N] [--console-cpus auto|none]
        [--json FILE]

For a 640 x 480 and a 320 x 240 camera: a 30 Hz `straight` run through the blob detector's
rendered frames, paced at real time (`PacedOperator`), its console served on loopback as
`tiltrack run --console` serves it (`ConsoleProcess`: a process of its own at a lower priority,
on a CPU apart from the loop's; `--console-cpus none`: wherever the system puts it), watched
by a client that stands for the remote computer, so kept off the loop's CPUs too and at
niceness --niceness: the page in Debian's chromium (tests/browser.py; `make test` installs
it), or a WebSocket client in a process of its own that takes every message and decodes
nothing. Reports:
- the latency from a frame being rendered to it being painted on the page (the frame carries
  its render time; the page takes the time in the next animation frame after drawing it), or
  to its arrival at the socket client: median, 95th percentile and largest, over a run of
  --seconds after its first second; the frames per second there;
- the console's cost to the loop: the loop's busy time per step (`PacedOperator.busy_s`: the
  plant, camera, detector and controller, not the pacing's wait) in one run of --cost-seconds
  whose segments of --segment steps go in the order ABBA ABBA ...:
  A, the run without the console: its process stopped (SIGSTOP: it takes no CPU time),
  nothing handed over, the loop on all the CPUs with OpenCV's threads as they were
  (`ConsoleProcess.suspend`), and the client's processes stopped too (a browser idling on
  this machine would slow the loop on the CPUs it now shares);
  B, the console serving the client.
  Each segment's first DROP steps are left out (the switch falls in them). This machine's
  speed drifts by a fifth over minutes, and one run's differs from the next by more than the
  console's cost; neighbouring half seconds see the same machine. Given: the median of the
  ratios of neighbouring A and B segments' medians, with its 95 % bootstrap interval (the
  figure: the machine's drift falls out of each ratio; medians, as a scheduler's hiccup on a
  loaded machine moves a mean by more than the console); beside it the ratio of the medians
  of all B steps and all A steps, and of their means (both moved by the drift).
Needs the console and vision extras, and selenium and Chromium for the page.
"""

import argparse
import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Collection
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests' browser

from tests.browser import chromium, wait_for

from tiltrack.cli import _with_vision
from tiltrack.console.operator import ConsoleOperator
from tiltrack.console.process import ConsoleProcess, console_placement
from tiltrack.console.server import PacedOperator
from tiltrack.params import Scenario
from tiltrack.scenario import load_builtin
from tiltrack.sim.loop import run_loop
from tiltrack.vision.camera import RenderedCamera, camera_seed

DROP = 4  # each segment's first steps: the switch between A and B falls in them
SKIP_S = 1.0  # the latency run's first second: its start-up (the JIT's caches, the page's)

# A page elsewhere: a WebSocket client that takes every message and decodes nothing; it
# gives each frame's arrival time and render time [ms].
SOCKET_CLIENT = """
import json, sys
import time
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


def scenario_at(width: int, seconds: float) -> Scenario:
    """`straight` through the blob detector, its camera scaled to `width` px wide."""
    base = _with_vision(load_builtin("straight"), "blob")
    scale = width / base.camera.image_width
    c = base.camera
    camera = dataclasses.replace(c, image_width=width, image_height=round(c.image_height * scale),
                                 fx=c.fx * scale, fy=c.fy * scale, cx=c.cx * scale,
                                 cy=c.cy * scale)
    x, y, d = base.controller.desired
    controller = dataclasses.replace(base.controller, desired=(x * scale, y * scale, d * scale))
    return dataclasses.replace(base, camera=camera, controller=controller,
                               simulation=dataclasses.replace(base.simulation, duration=seconds))


class Alternating:
    """A `StatePublisher`: the console served in segments of `steps` steps in the order
    ABBA ABBA ... (A: a run without it, the console suspended and the client's `processes`
    stopped; B: serving them)."""

    def __init__(self, console: ConsoleProcess, steps: int, processes: list[int]) -> None:
        self.console, self.operator, self.steps = console, console.operator, steps
        self.processes = processes
        self._handed = 0

    def signal_client(self, number: int) -> None:
        for pid in self.processes:
            try:
                os.kill(pid, number)
            except ProcessLookupError:
                pass

    @staticmethod
    def serving(segment: NDArray[np.int64]) -> NDArray[np.bool_]:
        """Whether segments are B (the console serving)."""
        return np.isin(segment % 4, (1, 2))

    def hand_over(self) -> None:
        if self._handed % self.steps == 0:
            if self.serving(np.array(self._handed // self.steps)):
                self.signal_client(signal.SIGCONT)
                self.console.resume()
            else:
                self.console.suspend()
                self.signal_client(signal.SIGSTOP)
        self.console.hand_over()
        self._handed += 1

    def publish_step(self, t: float, record: Any) -> None:
        self.console.publish_step(t, record)


class Client:
    """What watches the console: the page in a Chromium driver, or the socket client."""

    def __init__(self, driver: Any | None, console: ConsoleProcess, niceness: int) -> None:
        self.driver, self._socket = driver, None
        if driver is not None:
            driver.get(f"http://{console.address}/?role=viewer")
            wait_for(driver, "return document.getElementById('role').textContent === 'viewer'")
            return
        aside = None if console.placement is None else console.placement[1]

        def lower() -> None:
            os.nice(niceness)
            if aside is not None:
                os.sched_setaffinity(0, aside)

        self._socket = subprocess.Popen(
            [sys.executable, "-c", SOCKET_CLIENT, f"ws://{console.address}/ws?role=viewer"],
            stdout=subprocess.PIPE, text=True, preexec_fn=lower)
        assert self._socket.stdout is not None and self._socket.stdout.readline() == "open\n"

    def processes(self) -> list[int]:
        """The client's processes: the socket client, or the WebDriver and its browser's."""
        if self._socket is not None:
            return [self._socket.pid]
        children: dict[int, list[int]] = {}
        for entry in filter(str.isdigit, os.listdir("/proc")):
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            children.setdefault(int(stat.rsplit(")", 1)[1].split()[1]), []).append(int(entry))
        assert self.driver is not None
        found, todo = [], [self.driver.service.process.pid]
        while todo:
            found.append(todo.pop())
            todo.extend(children.get(found[-1], []))
        return found

    def mark(self) -> Any:
        """Where the page stands now (its frames painted, its clock, its latencies)."""
        if self.driver is None:
            return None
        return self.driver.execute_script(
            "return [window.tiltrack.frames, performance.now(), "
            "window.tiltrack.latencies.length]")

    def frames(self, since: Any, started: float) -> tuple[float, NDArray[np.float64]]:
        """The frames per second and the latencies [ms] since `mark`'s `since` (the page) or
        after `started` + SKIP_S (the socket client, which ends here)."""
        if self.driver is not None:
            f0, w0, skip = since
            f1, w1, latencies = self.driver.execute_script(
                "return [window.tiltrack.frames, performance.now(), window.tiltrack.latencies]")
            return (f1 - f0) / ((w1 - w0) / 1000.0), np.asarray(latencies[skip:], float)
        assert self._socket is not None
        stdout, _ = self._socket.communicate(timeout=90)
        arrived = np.asarray(json.loads(stdout.splitlines()[-1]), float).reshape(-1, 2)
        later = arrived[arrived[:, 0] > (started + SKIP_S) * 1000.0]
        return ((len(later) - 1) / ((later[-1, 0] - later[0, 0]) / 1000.0),
                later[:, 0] - later[:, 1])

    def close(self) -> None:
        if self._socket is not None and self._socket.poll() is None:
            self._socket.kill()
            self._socket.wait()


def paced_run(scenario: Scenario, driver: Any | None, niceness: int, cpus: str,
              segment: int | None = None) -> dict[str, Any]:
    """One paced run with its console served (on `cpus`, `ConsoleProcess`'s) and watched
    (`segment`: in alternating segments of that many steps, for the cost; None: throughout,
    for the frames)."""
    operator = ConsoleOperator(scenario)
    console = ConsoleProcess(operator, None, cpus=cpus)
    camera = RenderedCamera(scenario, camera_seed(scenario, 0), console, console.frame_buffer)
    out: dict[str, Any] = {}
    with ExitStack() as stack:
        stack.callback(console.stop)
        client = Client(driver, console, niceness)
        stack.callback(client.close)
        publisher: Any = console
        if segment is not None:
            publisher = Alternating(console, segment, client.processes())
            stack.callback(publisher.signal_client, signal.SIGCONT)  # (it may end in an A)
        pacer = PacedOperator(publisher, keep_busy=True)
        loop = threading.Thread(target=lambda: run_loop([scenario], None, {0: camera},
                                                        controller=pacer))
        started = time.time()
        loop.start()
        time.sleep(SKIP_S)
        since = client.mark()
        loop.join()
        if isinstance(publisher, Alternating):
            publisher.signal_client(signal.SIGCONT)
        console.stop()
        if segment is None:
            out["fps"], out["latency_ms"] = client.frames(since, started)
    out["busy_ms"] = np.asarray(pacer.busy_s) * 1e3
    return out


def cost(busy_ms: NDArray[np.float64], segment: int, rng: np.random.Generator
         ) -> dict[str, Any]:
    """The console's cost from an alternating run's busy times (`Alternating`)."""
    step = np.arange(1, busy_ms.size + 1)  # busy_s[i]: step i + 1 (the first has none)
    seg = step // segment
    kept = (step % segment >= DROP) & (seg >= 4)  # after the first ABBA: the start-up
    served = Alternating.serving(seg)
    without, served_steps = busy_ms[kept & ~served], busy_ms[kept & served]
    ratios = []
    for s in range(4, int(seg.max()), 2):  # neighbours: (A, B) then (B, A)
        a, b = busy_ms[kept & (seg == s)], busy_ms[kept & (seg == s + 1)]
        if a.size and b.size:
            ratios.append(np.median(b) / np.median(a) if not served[s]
                          else np.median(a) / np.median(b))
    pairs = np.asarray(ratios)
    low, high = np.percentile([np.median(rng.choice(pairs, pairs.size)) for _ in range(2000)],
                              [2.5, 97.5])
    return {"busy_ms_without": float(np.median(without)),
            "busy_ms_with": float(np.median(served_steps)),
            "ratio_of_medians": float(np.median(served_steps) / np.median(without)),
            "ratio_of_means": float(served_steps.mean() / without.mean()),
            "pair_ratio_median": float(np.median(pairs)),
            "pair_ratio_median_95": [float(low), float(high)], "pairs": int(pairs.size)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0,
                        help="the latency run's length [s]")
    parser.add_argument("--cost-seconds", type=float, default=90.0,
                        help="the cost run's length [s]")
    parser.add_argument("--segment", type=int, default=15,
                        help="the cost run's segments [steps] (15: half a second)")
    parser.add_argument("--widths", type=int, nargs="+", default=[640, 320],
                        help="the camera's widths [px] (4:3)")
    parser.add_argument("--json", type=Path, help="write the figures here too")
    parser.add_argument("--client", choices=("page", "socket"), default="page",
                        help="what watches: the page in Chromium on this machine, or a "
                        "WebSocket client (a page elsewhere: it takes the messages, decodes "
                        "and paints nothing; latency to arrival)")
    parser.add_argument("--niceness", type=int, default=19,
                        help="the client's niceness (19: lowest priority, standing for the "
                        "remote computer)")
    parser.add_argument("--console-cpus", choices=("auto", "none"), default="auto",
                        help="where the console's process runs (ConsoleProcess's cpus; none: "
                        "not apart from the loop)")
    args = parser.parse_args()
    report: dict[str, Any] = {}
    rng = np.random.default_rng(0)  # the ratios' bootstrap
    placement = console_placement(os.sched_getaffinity(0), args.console_cpus)  # (its own)
    aside: Collection[int] | None = None if placement is None else placement[1]
    with ExitStack() as stack:
        driver = (stack.enter_context(chromium(niceness=args.niceness, cpus=aside))
                  if args.client == "page" else None)
        for width in args.widths:
            frames = paced_run(scenario_at(width, args.seconds), driver, args.niceness,
                               args.console_cpus)
            scenario = scenario_at(width, args.cost_seconds)
            costs = cost(paced_run(scenario, driver, args.niceness, args.console_cpus,
                                   args.segment)["busy_ms"], args.segment, rng)
            late, fps = frames["latency_ms"], frames["fps"]
            size = f"{width}x{scenario.camera.image_height}"
            report[size] = {
                "client": args.client, "placement": [sorted(p) for p in placement or ()],
                "latency_ms": {"median": float(np.median(late)),
                               "p95": float(np.percentile(late, 95)),
                               "max": float(late.max()), "frames": int(late.size)},
                "fps": float(fps), "cost": costs}
            reach = "paint" if args.client == "page" else "arrival"
            print(f"{size}: frame to {reach} median {np.median(late):.1f} ms, p95 "
                  f"{np.percentile(late, 95):.1f} ms, max {late.max():.1f} ms over {late.size} "
                  f"frames; {fps:.1f} fps")
            low, high = costs["pair_ratio_median_95"]
            print(f"{size}: the loop's busy time per step with the console against without "
                  f"it, {costs['pairs']} neighbouring segments: median ratio "
                  f"{costs['pair_ratio_median']:.3f} (95 % interval {low:.3f} to {high:.3f}); "
                  f"all steps: medians {costs['busy_ms_with']:.3f} against "
                  f"{costs['busy_ms_without']:.3f} ms (ratio {costs['ratio_of_medians']:.3f}), "
                  f"ratio of the means {costs['ratio_of_means']:.3f}")
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
