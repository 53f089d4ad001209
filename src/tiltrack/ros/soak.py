"""`tiltrack ros soak`: the controller node and the simulator node in lock step for a long run of
robot time, as fast as the machine allows, watching what hours on a robot would show.

The controller runs as its own process (`tiltrack ros controller`, on the simulator's stamped
boxes), the simulator in this one. Every `sample_s` seconds of robot time the soak reads each
node's resident memory (Linux: ``/proc/PID/status``); every step it keeps the controller's step
latency (box arrival to commands sent, from its diagnostics) and the step's CPU time (its own
work, in its thread: what a growing cost would show, where the latency also shows the machine's
other load). The report: the memory of each node over time and its growth after the first
sample, the steps done, missed and extrapolated, and the latency's median and 99th percentile
and the CPU time's median in each `window_s` of robot time.
"""

import dataclasses
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from tiltrack.params import ParameterError, Scenario

__all__ = ["LOCKSTEP_PARAMETERS", "SOAK_CONTROLLER_ARGS", "latency_windows", "resident_mb",
           "run_ros_soak"]

LOCKSTEP_PARAMETERS = ("-p", "stamped_boxes:=true", "-p", "sync_timeout:=5.0",
                       "-p", "input_reliability:=reliable")
"""The controller's parameters in lock step with `ros sim`: the simulator's stamped boxes
(`target/box`), each step waiting for its own inputs longer than the simulator waits for its
answer (`SimulatorNode`'s `answer_timeout`), whatever order DDS delivers them in, and reliable
inputs, so that a loaded machine delays a step's inputs but never loses one."""

SOAK_CONTROLLER_ARGS = ("--ros-args", "-p", "use_sim_time:=true", *LOCKSTEP_PARAMETERS)
"""The controller's ROS arguments in a soak: the simulator's clock, in lock step."""

MAX_SOAK_S = 24 * 3600.0
"""The longest soak [s of robot time]."""


def resident_mb(pid: int) -> float:
    """A process's resident memory [MB] (Linux: VmRSS of /proc/PID/status; NaN elsewhere).

    Parameters
    ----------
    pid : int

    Returns
    -------
    float
    """
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


def latency_windows(t: np.ndarray, latency_ms: np.ndarray, window_s: float,
                    cpu_ms: np.ndarray | None = None) -> list[dict[str, float]]:
    """The latency's median and 99th percentile in consecutive windows of robot time.

    Parameters
    ----------
    t : ndarray
        Each step's robot time [s].
    latency_ms : ndarray
        Its latency [ms] (NaN: none reported).
    window_s : float
        The windows' length [s].
    cpu_ms : ndarray, optional
        Each step's CPU time [ms] (NaN: none reported): its median joins each window.

    Returns
    -------
    list of dict
        start_s, end_s, steps, median_ms, p99_ms (and cpu_median_ms) for each window with a
        latency in it.
    """
    out: list[dict[str, float]] = []
    if t.size == 0:
        return out
    for start in np.arange(0.0, float(t[-1]) + 1e-9, window_s):
        inside = (t >= start) & (t < start + window_s) & np.isfinite(latency_ms)
        if np.any(inside):
            values = latency_ms[inside]
            window = {"start_s": float(start), "end_s": float(start + window_s),
                      "steps": int(values.size), "median_ms": float(np.median(values)),
                      "p99_ms": float(np.percentile(values, 99))}
            if cpu_ms is not None:
                cpu = cpu_ms[inside]
                cpu = cpu[np.isfinite(cpu)]
                window["cpu_median_ms"] = float(np.median(cpu)) if cpu.size else math.nan
            out.append(window)
    return out


def run_ros_soak(scenario: Scenario, duration: float, out: Path | None,
                 window_s: float = 600.0, sample_s: float = 60.0,
                 wait: float = 120.0) -> dict[str, Any]:
    """Run the two nodes in lock step for `duration` seconds of robot time; the report.

    Parameters
    ----------
    scenario : Scenario
        The world (its duration is replaced by `duration`).
    duration : float
        Robot time [s], in (0, 86400].
    out : Path or None
        Folder for soak.json (written atomically).
    window_s : float
        The latency windows' length [s of robot time].
    sample_s : float
        The memory samples' spacing [s of robot time].
    wait : float
        Wall seconds to wait for the controller to start.

    Returns
    -------
    dict
        The report (see the module's docstring).

    Raises
    ------
    ParameterError
        A duration out of range, or a controller that did not start.
    """
    import rclpy

    from tiltrack.ros.main import _init
    from tiltrack.ros.sim_node import SimulatorNode

    if not (math.isfinite(duration) and 0 < duration <= MAX_SOAK_S):
        raise ParameterError(f"--duration: must be in (0, {MAX_SOAK_S:g}] s (got {duration})")
    world = dataclasses.replace(scenario, simulation=dataclasses.replace(
        scenario.simulation, duration=duration))
    env = os.environ | {"PYTHONUNBUFFERED": "1"}
    controller = subprocess.Popen([sys.executable, "-m", "tiltrack.cli", "ros", "controller",
                                   *SOAK_CONTROLLER_ARGS], env=env, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
    context = _init([])
    node = None
    try:
        node = SimulatorNode(world, lockstep=True, context=context)
        if not node.wait_for_controller(wait):
            raise ParameterError(f"ros soak: no controller after {wait:g} s")
        dt = world.simulation.dt
        every = max(1, round(sample_s / dt))
        memory: list[dict[str, float]] = []
        own = os.getpid()

        def sample(steps: int) -> None:
            if steps // every > len(memory) - 1 or not memory:
                memory.append({"robot_s": steps * dt, "wall_s": time.monotonic() - start,
                               "simulator_mb": resident_mb(own),
                               "controller_mb": resident_mb(controller.pid)})

        start = time.monotonic()
        result = node.run(sample, record_stride=every)
        wall = time.monotonic() - start
        sample(world.simulation.n_steps)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        if controller.poll() is None:
            controller.terminate()
        controller.wait(30)
    assert node is not None
    t, latency, cpu = node.answer_times(), node.answer_latencies_ms(), node.answer_cpu_ms()
    first = memory[1] if len(memory) > 1 else memory[0]
    report: dict[str, Any] = {
        "robot_s": world.simulation.n_steps * dt, "wall_s": wall,
        "real_time_factor": world.simulation.n_steps * dt / wall if wall > 0 else math.inf,
        "steps": world.simulation.n_steps, "steps_answered": int(t.size),
        "missed_answers": node.missed_answers, "extrapolated_steps": node.extrapolated_steps,
        "memory_mb": memory,
        "memory_growth_after_first_sample_mb": {
            name: memory[-1][name] - first[name] for name in ("simulator_mb", "controller_mb")},
        "latency_windows": latency_windows(t, latency, window_s, cpu),
        "final_errors_px": dict(zip(("x_e", "y_e", "d_e"), map(float, result.errors[-1]),
                                    strict=True)),
    }
    if out is not None:
        from tiltrack.io import json_safe, json_writer, write_atomically

        write_atomically(out, {"soak.json": json_writer(json_safe(report))})
    return report
