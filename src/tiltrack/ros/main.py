"""The `tiltrack ros controller` and `tiltrack ros sim` commands: start a node, spin, report.

ROS arguments follow ``--ros-args`` (remappings ``-r from:=to``, parameters ``-p name:=value``,
``use_sim_time``), as for any ROS 2 node.
"""

import math
import signal
import sys
import time
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from tiltrack.control.settings import MAX_WAIT_S, NodeSettings
from tiltrack.params import ParameterError, Scenario
from tiltrack.progress import progress_bar
from tiltrack.sim.result import EXIT_INTERRUPTED, RunInterrupted

__all__ = ["latency_stats", "run_console", "run_controller", "run_sim"]


def latency_stats(seconds: Sequence[float]) -> dict[str, float | int]:
    """Median, 99th percentile and maximum of step latencies, in milliseconds.

    Parameters
    ----------
    seconds : sequence of float
        Latencies [s].

    Returns
    -------
    dict
        count, median_ms, p99_ms, max_ms (NaN when empty).
    """
    a = np.asarray(seconds, float) * 1e3
    if a.size == 0:
        return {"count": 0, "median_ms": math.nan, "p99_ms": math.nan, "max_ms": math.nan}
    return {"count": int(a.size), "median_ms": float(np.median(a)),
            "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}


def _stop(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def _spin(executor: Any, context: Any, duration: float | None) -> None:
    """Spin until Ctrl-C, SIGTERM or the context's shutdown, or for `duration` wall seconds."""
    end = math.inf if duration is None else time.monotonic() + duration
    try:
        while context.ok() and time.monotonic() < end:
            executor.spin_once(timeout_sec=min(0.1, max(end - time.monotonic(), 0.0)))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


def _init(ros_args: Sequence[str]) -> Any:
    context = rclpy.Context()
    rclpy.init(args=["tiltrack", *ros_args], context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    # SIGTERM (a process manager, a test) ends the node as Ctrl-C does: cleanly, with a report.
    signal.signal(signal.SIGTERM, _stop)
    return context


def run_controller(scenario: Scenario, detector: str | None, duration: float | None,
                   stats: Path | None, ros_args: Sequence[str],
                   intrinsics: dict[str, float] | None = None,
                   limits_given: Collection[str] = (), record: Path | None = None) -> None:
    """Run the controller node until interrupted (or for `duration` wall seconds).

    Parameters
    ----------
    scenario : Scenario
        The controller's defaults.
    detector : str or None
        A built-in detector on `camera/image_raw`, or None for `target/roi`.
    duration : float or None
        Wall seconds to run; None runs until Ctrl-C or SIGTERM.
    stats : Path or None
        Write the step latencies' statistics here (JSON) at the end.
    ros_args : sequence of str
        ``--ros-args ...``.
    intrinsics : dict, optional
        fx, fy, cx, cy (and the image size) of a calibration file: over the parameters, under
        a CameraInfo on `camera_info`.
    limits_given : collection of str
        The command limits the scenario's file gave (`ControllerNode`); the others are
        the robot's safe defaults unless a ROS parameter gives them.
    record : Path or None
        Record what the node receives and sends in this MCAP file (`tiltrack.ros.record`).
    """
    from tiltrack.ros.controller_node import ControllerNode

    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ParameterError(f"--duration: must be > 0 s (got {duration})")
    context = _init(ros_args)
    recorder = None
    if record is not None:
        from tiltrack.ros.record import NodeRecorder

        recorder = NodeRecorder(record)
    try:
        node = ControllerNode(scenario, detector, intrinsics=intrinsics, context=context,
                              limits_given=limits_given, recorder=recorder)
    except ParameterError:
        rclpy.try_shutdown(context=context)
        if recorder is not None:
            recorder.close().unlink()  # nothing half-written, nothing of a node never started
        raise
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        _spin(executor, context, duration)
    finally:
        result = latency_stats(list(node.step_seconds)) | {"steps": node.steps}
        timing = (f"box to commands: median {result['median_ms']:.3f} ms, p99 "
                  f"{result['p99_ms']:.3f} ms" if node.steps else "no box received")
        print(f"tiltrack ros controller: {node.steps} steps; {timing}", file=sys.stderr)
        if stats is not None:
            from tiltrack.io import json_safe, json_writer, write_atomically

            write_atomically(stats.parent, {stats.name: json_writer(json_safe(result))})
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        if recorder is not None:
            path = recorder.close()
            print(f"tiltrack ros controller: recorded {recorder.recorded} messages in {path}",
                  file=sys.stderr)


def run_console(scenario: Scenario, serve_console: Any, video: bool, controller_node: str,
                duration: float | None, ros_args: Sequence[str]) -> None:
    """Serve the remote console on a ROS graph until interrupted (or for `duration` s).

    Parameters
    ----------
    scenario : Scenario
        The controller's settings as the console starts knowing them (its camera, desired
        features, gains).
    serve_console : callable
        Given the console's operator, serves it: returns (the running server, its hub)
        (`tiltrack.cli`: the address, the token and TLS).
    video : bool
        Show `camera/image_raw` (the vision extra).
    controller_node : str
        The controller node's name.
    duration : float or None
        Wall seconds to run; None runs until Ctrl-C or SIGTERM.
    ros_args : sequence of str
        ``--ros-args ...``.
    """
    from tiltrack.control.settings import belief_scenario
    from tiltrack.ros.console_node import ConsoleNode, RosOperator

    context = _init(ros_args)
    operator = RosOperator(scenario)
    running, hub = serve_console(operator)
    frames = None
    if video:
        from tiltrack.console.frames import ConsoleFrames

        frames = ConsoleFrames(hub, belief_scenario(scenario))
    operator.node = node = ConsoleNode(hub, frames, controller_node, context=context)
    # A console's set_parameters call waits, in the server's thread, for the answer this
    # executor takes.
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        _spin(executor, context, duration)
    finally:
        if frames is not None:
            frames.close()
        running.stop()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def run_sim(scenario: Scenario, rate_factor: float, lockstep: bool, publish_image: bool,
            out: Path | None, wait: float, ros_args: Sequence[str],
            tilt: NodeSettings | None = None, mcap: Path | None = None) -> int:
    """Run the simulator node through the scenario, then write its trace.

    Parameters
    ----------
    scenario : Scenario
        The world (its duration is the run's).
    rate_factor : float
        Simulated seconds per wall second.
    lockstep : bool
        Wait for the controller's answer each period.
    publish_image : bool
        Publish rendered frames on `camera/image_raw`.
    out : Path or None
        Folder for trace.csv and summary.json.
    wait : float
        Wall seconds to wait for a controller before starting (0: start at once).
    ros_args : sequence of str
        ``--ros-args ...``.
    tilt : NodeSettings, optional
        How the controller commands the tilt (`SimulatorNode`).
    mcap : Path or None
        Write the run as ROS 2 messages in this MCAP file (`tiltrack.recording.run`).

    Returns
    -------
    int
        The exit status: 0, or 130 when interrupted (the steps done are written, marked
        partial in summary.json).
    """
    from tiltrack.ros.sim_node import SimulatorNode

    if not (math.isfinite(wait) and 0 <= wait <= MAX_WAIT_S):
        raise ParameterError(f"--wait: must be in [0, {MAX_WAIT_S:g}] s (got {wait})")
    frames = None
    if mcap is not None and publish_image:  # the frames published are recorded too
        from tiltrack.recording.run import FrameRecorder

        frames = FrameRecorder(scenario.camera)
    context = _init(ros_args)
    try:
        node = SimulatorNode(scenario, rate_factor, lockstep, publish_image, tilt=tilt,
                             frame_sink=frames, context=context)
    except ParameterError:
        rclpy.try_shutdown(context=context)
        raise
    interrupted: RunInterrupted | None = None
    try:
        if wait > 0 and not node.wait_for_controller(wait):
            print(f"tiltrack ros sim: no controller after {wait:g} s; starting anyway",
                  file=sys.stderr)
        start = time.monotonic()
        with progress_bar(scenario.simulation.n_steps, "ros sim") as progress:
            result = node.run(progress)
    except RunInterrupted as stop:  # write what was simulated, marked partial
        interrupted, result = stop, stop.partial
        print(f"tiltrack ros sim: {stop}", file=sys.stderr)
    except (KeyboardInterrupt, ExternalShutdownException):
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        print("tiltrack ros sim: interrupted before the first step; nothing written",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    wall = time.monotonic() - start
    missed, first_missed = node.missed_answers, node.first_missed_answer
    base_stops, extrapolated = node.base_timeouts, node.extrapolated_steps
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    sim = result.scenario.simulation
    errors = result.errors
    steps = len(result.trace)
    tail = result["t"] >= result["t"][-1] - 10.0
    final = dict(zip(("x_i", "y_i", "d_x"), map(float, errors[-1]), strict=True))
    metrics: dict[str, Any] = {
        "wall_s": wall, "simulated_s": steps * sim.dt,
        "real_time_factor": steps * sim.dt / wall if wall > 0 else math.inf,
        "missed_answers": missed,
        "first_missed_answer_s": first_missed,
        "base_timeout_steps": base_stops,  # steps the base stopped itself: no cmd_vel in time
        "extrapolated_steps": extrapolated,  # the controller's, from its diagnostics
        "final_errors_px": final,
        "max_abs_error_last_10s_px": dict(zip(
            ("x_i", "y_i", "d_x"), map(float, np.nanmax(np.abs(errors[tail]), axis=0)),
            strict=True)),
    }
    print(f"tiltrack ros sim: {steps} steps in {wall:.1f} s "
          f"(x{metrics['real_time_factor']:.2f} real time), {missed} answers missed; final "
          "errors " + ", ".join(f"{k} {v:+.3f}" for k, v in final.items())
          + " px", file=sys.stderr)
    if out is not None:
        from tiltrack.io import (
            json_safe,
            json_writer,
            summary_dict,
            text_writer,
            trace_csv,
            write_atomically,
        )

        write_atomically(out, {"trace.csv": text_writer(trace_csv(result)),
                               "summary.json": json_writer(json_safe(summary_dict(
                                   result, metrics, interrupted)))})
        print(f"tiltrack ros sim: wrote {out}{' (partial)' if interrupted else ''}",
              file=sys.stderr)
    if mcap is not None:
        from tiltrack.recording.run import run_messages, run_topics, write_recording

        write_recording(mcap, scenario, run_topics(frames is not None),
                        run_messages(result, frames))
        print(f"tiltrack ros sim: wrote {mcap}", file=sys.stderr)
    return 0 if interrupted is None else EXIT_INTERRUPTED
