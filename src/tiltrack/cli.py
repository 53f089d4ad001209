"""The `tiltrack` command.

    tiltrack paper --out DIR            the paper's experiment (Table I, Fig. 5)
    tiltrack run FILE.toml --out DIR    any scenario file (or a built-in name)
    tiltrack robustness --out DIR       the robustness studies: figures and numbers
    tiltrack suite [--controllers K ...] [--seeds N] --out DIR
                                        every controller on the benchmark suite's scenarios
    tiltrack sweep SPEC.toml --out DIR [--scheduler ADDRESS | --workers N | --in-process]
                                        a Monte Carlo sweep, on Dask (resumable)
    tiltrack live --source VIDEO --detector blob|aruco|face --out DIR
                                        the detector and the controller on a real video
    tiltrack ros controller [--scenario S] [--detector D] [--ros-args ...]
                                        the controller as a ROS 2 node (the ros extra)
    tiltrack ros sim SCENARIO [--rate-factor R | --lockstep] [--out DIR] [--ros-args ...]
                                        a scenario's world as a ROS 2 node
    tiltrack ros soak [SCENARIO] --duration S [--out DIR]
                                        both nodes in lock step for hours of robot time
    tiltrack scenarios                  the built-in scenarios
    tiltrack show NAME                  a built-in scenario's resolved TOML

Bad input prints one line naming the field and the allowed range, and exits with status 2.
"""

import argparse
import io
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tiltrack import __version__
from tiltrack.arguments import NumberArgument
from tiltrack.control.settings import MAX_WAIT_S
from tiltrack.controllers import CONTROLLERS
from tiltrack.detectors import DETECTORS, vision_detectors
from tiltrack.extras import install_hint
from tiltrack.params import WORLD_ENGINES, ParameterError, Scenario
from tiltrack.sim.result import EXIT_INTERRUPTED

EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors as the project's: one line, exit 2 (the usage is in --help)."""

    def error(self, message: str) -> Any:  # argparse's hook; never returns
        self.exit(EXIT_BAD_INPUT, f"tiltrack: error: {message} (see {self.prog} --help)\n")


# Each numeric option's range, one home: what a robot, a camera and this machine can mean.
SECONDS = NumberArgument(0.0, 86_400.0, "s", open_low=True)  # up to a day
FRAME_RATE = NumberArgument(0.0, 1000.0, "Hz", open_low=True)
GIF_SECONDS = NumberArgument(0.0, 60.0, "s", open_low=True)  # a GIF holds every frame
FRAME_INDEX = NumberArgument(0, 10_000_000, integer=True)
SQUARE_SIDE = NumberArgument(0.0, 1.0, "m", open_low=True)
STRIDE = NumberArgument(1, 10_000, integer=True)
TRIALS = NumberArgument(1, 1000, integer=True)
WORKERS = NumberArgument(1, 1024, integer=True)
BUDGET = NumberArgument(1, 100_000, integer=True)  # a tuning's candidates
RATE_FACTOR = NumberArgument(0.0, 1000.0, open_low=True)
WAIT_SECONDS = NumberArgument(0.0, MAX_WAIT_S, "s")
PORT = NumberArgument(0, 65_535, integer=True)


def console_cpus_argument(text: str) -> str | frozenset[int]:
    """An argparse type: --console-cpus as `console_placement` takes it, CPU numbers ('3',
    '2,3') as a set, a word as it is (`console_placement` checks both when the console starts,
    and refuses what it does not take in one line)."""
    try:
        return frozenset(int(c) for c in text.split(","))
    except ValueError:
        return text


def _resolve(spec: str) -> Scenario:
    from tiltrack.scenario import resolve_scenario  # (the CLI imports the model when it runs)

    return resolve_scenario(spec)


def _require_vision(what: str) -> None:
    try:
        import cv2  # noqa: F401
    except ImportError as exc:
        raise ParameterError(f"{what}: needs the vision extra ({install_hint('vision')})"
                             ) from exc


def _require_recording(what: str) -> None:
    try:
        import mcap  # noqa: F401
        import rosbags  # noqa: F401
    except ImportError as exc:
        raise ParameterError(f"{what}: needs the recording extra ({install_hint('recording')})"
                             ) from exc


def _check_mcap(path: Path) -> None:
    """--mcap's checks, before the run: the recording extra, and a folder to write in."""
    _require_recording("--mcap")
    if not path.resolve().parent.is_dir():
        raise ParameterError(f"--mcap: no folder for {str(path)!r}")


def _both(first: Any, second: Any) -> Any:
    """A frame sink that hands each frame to two, and closes the first (the video's)."""

    class Both:
        def __call__(self, info: Any) -> None:
            first(info)
            second(info)

        def close(self) -> Any:
            return first.close()

    return Both()


def _with_vision(scenario: Scenario, detector: str) -> Scenario:
    import dataclasses

    # Through Scenario's own checks (an ideal scenario's 'continuous' hold, say).
    return dataclasses.replace(scenario, vision=dataclasses.replace(scenario.vision,
                                                                    detector=detector))


def _with_world(scenario: Scenario, engine: str | None) -> Scenario:
    """The scenario in the world `engine` names (None: its own), checked before any work."""
    import dataclasses

    if engine is not None:
        scenario = dataclasses.replace(scenario, world=dataclasses.replace(scenario.world,
                                                                           engine=engine))
    if scenario.world.engine == "mujoco":
        import importlib.util

        if importlib.util.find_spec("mujoco") is None:  # (imported by tiltrack.physics only:
            # it reads MUJOCO_GL then)
            raise ParameterError(f"world.engine: 'mujoco' needs the physics extra "
                                 f"({install_hint('physics')})")
    return scenario


def _world(args: argparse.Namespace) -> None:
    """`tiltrack world export`: a scenario's robot as an MJCF file MuJoCo loads."""
    scenario = _with_world(_resolve(args.name), "mujoco")
    from tiltrack.io import text_writer, write_file_atomically
    from tiltrack.physics.mjcf import robot_mjcf

    write_file_atomically(args.out, text_writer(robot_mjcf(scenario)))
    print(f"world: wrote {args.out} (MuJoCo's viewer: python -m mujoco.viewer "
          f"--mjcf={args.out})")


@dataclass(frozen=True)
class ConsoleOptions:
    """Where and how the console is served (`--host`, `--port`, `--token-file`, TLS)."""

    host: str = "127.0.0.1"
    port: int = 8800
    token_file: Path | None = None
    certfile: Path | None = None
    keyfile: Path | None = None
    talk_play: str | None = None
    talk_record: str | None = None
    cpus: str | frozenset[int] = "auto"  # --console-cpus (a console in its own process)
    allow_hosts: tuple[str, ...] = ()  # --allow-host

    @classmethod
    def of(cls, args: argparse.Namespace) -> "ConsoleOptions":
        """The options a command line gave."""
        return cls(args.host, args.port, args.token_file, args.certfile, args.keyfile,
                   args.talk_play, args.talk_record, getattr(args, "console_cpus", "auto"),
                   tuple(args.allow_host or ()))


def _add_console_arguments(parser: argparse.ArgumentParser, switch: bool = True) -> None:
    """The console's options; `switch`: with --console to turn it on."""
    if switch:
        parser.add_argument("--console", action="store_true", help="serve the remote console "
                            "(the console extra)")
        parser.add_argument("--console-cpus", type=console_cpus_argument, default="auto",
                            metavar="auto|none|CPUS", help="the CPUs the console's process "
                            "runs on, the loop's on the others (auto: the last one, given two "
                            "or more; none: not pinned)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="the console's address (beyond loopback it needs a token)")
    parser.add_argument("--port", type=PORT, default=8800, help="the console's port (0: any)")
    parser.add_argument("--token-file", type=Path, help="the console's token (else one is "
                        "made beyond loopback, printed once)")
    parser.add_argument("--allow-host", action="append", metavar="NAME", help="a Host name "
                        "the console answers to besides loopback's and --host's (repeatable; "
                        "any other is refused)")
    parser.add_argument("--certfile", type=Path, help="serve the console over TLS: its PEM "
                        "certificate (with --keyfile)")
    parser.add_argument("--keyfile", type=Path, help="the PEM private key of --certfile")
    parser.add_argument("--talk-play", metavar="FILE|alsa:DEV|pulse:DEV", help="talk: what the "
                        "robot says to the page (a sound file, looped, or a sound device)")
    parser.add_argument("--talk-record", metavar="FILE|alsa:DEV|pulse:DEV", help="talk: where "
                        "what the page says goes (a .wav file, or a sound device)")


def _console_access(options: ConsoleOptions) -> tuple[str | None, Any]:
    """The console's token and talk settings (the extra checked first)."""
    try:
        import tiltrack.console.server  # noqa: F401
    except ImportError as exc:
        raise ParameterError(f"--console: needs the console extra ({install_hint('console')}): "
                             f"{exc}") from exc
    from tiltrack.console.access import console_token, token_file_warning

    token = console_token(options.host, options.token_file)
    warning = token_file_warning(options.token_file)
    if warning is not None:
        print(f"tiltrack: warning: {warning}", file=sys.stderr)
    talk = None
    if options.talk_play is not None or options.talk_record is not None:
        from tiltrack.console.talk import TalkSettings

        talk = TalkSettings(options.talk_play, options.talk_record)
    return token, talk


def _print_console(url: str, token: str | None, options: ConsoleOptions) -> None:
    # A token generated here is printed this once, beside the address and never in it (a
    # browser keeps addresses): whoever reads this line can operate the robot. One from
    # --token-file is not printed at all.
    if token is None:
        print(f"console: {url}", flush=True)
    elif options.token_file is None:
        print(f"console: {url} token: {token} (type it into the page)", flush=True)
    else:
        print(f"console: {url} (type the token of {options.token_file} into the page)",
              flush=True)


def _serve_console(operator: Any, options: ConsoleOptions) -> Any:
    """Serve the console in this process (the ROS console's): (its running server, its hub)."""
    token, talk = _console_access(options)
    from tiltrack.console.server import ConsoleHub, serve
    from tiltrack.console.talk import RobotTalk

    hub = ConsoleHub(operator, token, talk=None if talk is None else RobotTalk(talk))
    running = serve(hub, options.host, options.port, certfile=options.certfile,
                    keyfile=options.keyfile, allow_hosts=options.allow_hosts)
    _print_console(running.url, token, options)
    return running, hub


def _console(scenario: Scenario, options: ConsoleOptions, then: Any = None) -> Any:
    """Serve the console for a run's loop from a process of its own: (the console, also the
    camera's sink after `then`; the paced operator that drives the loop)."""
    token, talk = _console_access(options)
    from tiltrack.console.operator import ConsoleOperator
    from tiltrack.console.process import ConsoleProcess
    from tiltrack.console.server import PacedOperator

    console = ConsoleProcess(ConsoleOperator(scenario), token, options.host, options.port,
                             options.certfile, options.keyfile, talk, then,
                             cpus=options.cpus, allow_hosts=options.allow_hosts)
    _print_console(console.url, token, options)
    return console, PacedOperator(console)


def _run_and_write(scenario: Scenario, out: Path, video: Path | None = None,
                   gif: Path | None = None, raw: bool = False, gif_seconds: float = 8.0,
                   console: ConsoleOptions | None = None, mcap: Path | None = None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from tiltrack.experiments import fig5 as experiment
    from tiltrack.io import (
        json_safe,
        json_writer,
        summary_dict,
        text_writer,
        trace_csv,
        write_atomically,
    )
    from tiltrack.plotting import PANELS, single_panel
    from tiltrack.progress import progress_bar
    from tiltrack.sim.result import RunInterrupted

    sink: Any = None
    if video is not None or gif is not None:
        flag = "--video" if video is not None else "--gif"
        _require_vision(flag)
        if scenario.vision.detector == "none":
            raise ParameterError(f"{flag}: needs a detector to see with (--vision blob|aruco|face "
                                 "or a [vision] section)")
        from tiltrack.vision.video import VideoSink

        for name, path in (("--video", video), ("--gif", gif)):
            if path is not None and not path.resolve().parent.is_dir():
                raise ParameterError(f"{name}: no folder for {str(path)!r}")
        sink = VideoSink(scenario, video, gif, gif_seconds, raw=raw)
    frames = None
    if mcap is not None:
        _check_mcap(mcap)
        if scenario.vision.detector != "none":  # frames exist: they are recorded too
            from tiltrack.recording.run import FrameRecorder

            frames = FrameRecorder(scenario.camera)
            sink = frames if sink is None else _both(sink, frames)
    interrupted: RunInterrupted | None = None
    served, controller = (_console(scenario, console, sink) if console is not None
                          else (None, None))
    try:
        # What sees each rendered frame: the video's sink, then the console's page.
        sees: Any = sink if served is None or scenario.vision.detector == "none" else served
        camera = None
        if sees is not None:
            from tiltrack.sim.world import scene_camera

            camera = scene_camera(scenario, 0, sees,
                                  None if sees is not served else served.frame_buffer)
        if served is not None:
            served.attach(camera)
        # Ctrl-C at a step's end, so the loop always turns it into a partial result.
        with progress_bar(scenario.simulation.n_steps, scenario.name,
                          defer_interrupt=True) as progress:
            try:
                data = experiment.run(scenario, camera, progress, controller)
            except RunInterrupted as stop:
                interrupted, data = stop, stop.partial
    finally:
        if served is not None:
            served.stop()
    if interrupted is not None:
        print(f"tiltrack: {interrupted}; writing what was simulated (summary.json: partial)",
              file=sys.stderr)
    if sink is not None and hasattr(sink, "close"):
        for path in sink.close():
            print(f"wrote {path}")
    if mcap is not None:
        from tiltrack.recording.run import run_messages, run_topics, write_recording

        write_recording(mcap, scenario, run_topics(frames is not None),
                        run_messages(data.result, frames))
        print(f"wrote {mcap}")
    figure = experiment.plot(data)

    def png(fig: Any) -> Any:
        return lambda path: fig.savefig(path, format="png", dpi=110)

    writers = {
        "trace.csv": text_writer(trace_csv(data.result)),
        "summary.json": json_writer(json_safe(summary_dict(data.result, data.metrics,
                                                           interrupted))),
        "fig5.png": png(figure),
    }
    for name in PANELS:
        writers[f"fig5_{name}.png"] = png(single_panel(name, data.result))
    written = write_atomically(out, writers)
    m = data.metrics
    print(f"{scenario.name}: {scenario.simulation.n_steps} steps at "
          f"{scenario.simulation.control_rate:g} Hz")
    for name, d in m["decay"].items():
        fitted = "n/a" if d["fitted_rate"] is None else f"{d['fitted_rate']:.4f}"
        print(f"  {name}: decay rate {fitted} 1/s (eq. 9: {d['eq9_rate']:.4f}), "
              f"final {m['final_errors_px'][name]:+.2e} px")
    ss = m["steady_state"]
    meas = ss["measured"]
    line = f"  steady state (last {ss['window_s']:g} s): v {meas['v']:.4f} m/s, w {meas['w']:.4f} rad/s"
    if ss["analytic"] is not None:
        line += f" (analytic: v {ss['analytic']['v']:.4f}, w {ss['analytic']['w']:.4f})"
    print(line)
    if m["min_si_px"] is not None:
        print(f"  min SI {m['min_si_px']:.1f} px")
    if not scenario.is_ideal:
        rms = ", ".join(f"{k} {v['second_half']:.3g}" for k, v in m["rms_image_error_px"].items()
                        if v["second_half"] is not None)
        print(f"  RMS image error, second half [px]: {rms}")
        est = m["velocity_estimate_rms_error"]["second_half"]
        print(f"  target velocity estimate: RMS error {est:.3g} m/s (second half)")
        lost = "n/a (cut short)" if m["time_lost_s"] is None else f"{m['time_lost_s']:.2f} s"
        print(f"  time lost {lost}, coasting {m['time_coasting_s']:.2f} s, "
              f"mode switches {m['mode_switches']}, fallback entries {m['fallback_entries']}")
        noise = m["noise_estimate"]
        if noise["final_px"] is not None:
            print(f"  detector noise estimate: {noise['median_second_half_px']:.3g} px "
                  f"(median, second half; the filter's assumed measurement noise "
                  f"{noise['assumed_px']:g} px, [estimator] measurement_noise_px)")
        if scenario.vision.detector != "none" and m["detection_rate"] is not None:
            fe = m["feature_error_px"]
            errs = ", ".join(f"{k} {v['rms']:.2f}" for k, v in fe.items() if v is not None)
            print(f"  {scenario.vision.detector} detector: detection rate "
                  f"{m['detection_rate']:.3f} of the frames with the target in view "
                  f"({m['detection_rate_all_frames']:.3f} of all frames); RMS feature error "
                  f"[px]: {errs}")
    print(f"wrote {len(written)} files to {out}{' (partial)' if interrupted else ''}")
    return 0 if interrupted is None else EXIT_INTERRUPTED


def _vision(args: argparse.Namespace) -> None:
    _require_vision("vision")
    from tiltrack.vision.colour import gridded, parse_box, pick_colour, read_frame

    image = read_frame(args.source, args.frame)
    if args.tool == "frame":
        import cv2

        from tiltrack.io import write_file_atomically

        if args.out.suffix.lower() not in (".png", ".jpg", ".jpeg"):
            raise ParameterError(f"--out: must end in .png or .jpg (got {str(args.out)!r})")
        picture = image if args.no_grid else gridded(image)

        def write(path: Path) -> None:
            if not cv2.imwrite(str(path), picture):
                raise ParameterError(f"--out: cannot write {str(args.out)!r}")

        write_file_atomically(args.out, write)
        print(f"vision: frame {args.frame} ({image.shape[1]} x {image.shape[0]} px"
              f"{'' if args.no_grid else ', a grid every 50 px'}) written to {args.out}")
        return
    box = parse_box(args.box, image.shape[1], image.shape[0])
    print(pick_colour(image, box).toml(), end="")


def _calibrate(args: argparse.Namespace) -> None:
    _require_vision("calibrate")
    from tiltrack.io import write_file_atomically
    from tiltrack.vision.boards import parse_board
    from tiltrack.vision.calibrate import calibrate, source_frames, write_calibration

    board = parse_board(args.board, args.square, args.charuco)
    if args.out.suffix.lower() not in (".yaml", ".yml", ".xml"):
        raise ParameterError(f"--out: must end in .yaml, .yml or .xml (got {str(args.out)!r})")
    result = calibrate(source_frames(args.source), board, args.stride, args.free_k3)
    write_file_atomically(args.out, lambda path: write_calibration(result, path))
    k, d, std = result.camera_matrix, result.distortion, result.std or {}
    print(f"calibrate: {result.views} views of {result.frames} used; RMS reprojection error "
          f"{result.rms_px:.3f} px")
    print(f"  fx {k[0, 0]:.2f}  fy {k[1, 1]:.2f}  cx {k[0, 2]:.2f}  cy {k[1, 2]:.2f} px;  "
          f"distortion {' '.join(f'{v:+.4f}' for v in d)}"
          f"{'' if result.free_k3 else ' (k3 held at 0: --free-k3 fits it)'}")
    print("  standard deviations: " + ", ".join(f"{name} {std[name]:.3g}" for name in std
                                                if result.free_k3 or name != "k3"))
    worst = int(np.argmax(result.per_view_px))
    print(f"  per view: RMS {min(result.per_view_px):.3f} to {max(result.per_view_px):.3f} px "
          f"(the worst: view {worst})")
    assert result.covered is not None
    print(f"  coverage of the image ({result.covered.shape[1]} x {result.covered.shape[0]} "
          f"cells, # a cell with board corners): {100 * result.coverage_share:.0f} %")
    for row in result.covered:
        print("    " + "".join("#" if cell else "." for cell in row))
    if not result.corners_covered:
        print("tiltrack: warning: calibrate: no view puts the board in every corner of the "
              "image: the distortion there is extrapolated, not measured; add views with the "
              "board near each corner", file=sys.stderr)
    print(f"wrote {args.out}")


def _replay(args: argparse.Namespace) -> int:
    """`live --source RECORDING`: the recording's detections through the controller."""
    _require_recording("--source RECORDING")
    from tiltrack.io import text_writer, write_atomically
    from tiltrack.params import Scenario as ScenarioType
    from tiltrack.recording.replay import DEFAULT_TOPICS, REPLAY_COLUMNS, read_scenario, replay

    if args.features_topic and args.box_topic:
        raise ParameterError("--features-topic, --box-topic: give one of them")
    topics: dict[str, str] = {}
    for item in args.topic:
        role, _, name = item.partition("=")
        if role not in ("image", "odom", "joint_states", "cmd_vel") or not name.startswith("/"):
            raise ParameterError(f"--topic: expected image|odom|joint_states|cmd_vel=/TOPIC "
                                 f"(got {item!r})")
        topics[role] = name
    source = "features" if args.features_topic else "box" if args.box_topic else "image"
    if source == "image":
        if args.detector is None:
            raise ParameterError("--source RECORDING: give --detector (its images), "
                                 "--features-topic or --box-topic")
        _require_vision("--detector")
    else:
        topics[source] = args.features_topic or args.box_topic
    scenario = (_resolve(args.scenario) if args.scenario else read_scenario(args.source)
                or ScenarioType())
    done = replay(args.source, scenario, source, topics, detector=args.detector)
    buffer = io.StringIO()
    np.savetxt(buffer, done.commands, delimiter=",", header=",".join(REPLAY_COLUMNS),
               comments="", fmt="%.17g")
    write_atomically(args.out, {"commands.csv": text_writer(buffer.getvalue())})
    what = {"features": "stamped features", "box": "boxes",
            "image": f"frames ({args.detector})"}[source]
    line = (f"replay: {len(done.commands)} steps from the {what} on "
            f"{topics.get(source, DEFAULT_TOPICS[source])}, the controller of "
            f"{scenario.name!r}")
    if done.skipped:
        line += f" ({done.skipped} detections before the first odometry and tilt skipped)"
    answered = np.isfinite(done["recorded_v"])
    if answered.any():
        dv = np.max(np.abs(done["v"] - done["recorded_v"])[answered])
        dw = np.max(np.abs(done["w"] - done["recorded_w"])[answered])
        line += (f"; against the recorded {topics.get('cmd_vel', DEFAULT_TOPICS['cmd_vel'])} "
                 f"({answered.sum()} steps): max |dv| {dv:.3g} m/s, max |dw| {dw:.3g} rad/s")
    print(f"{line}; wrote {args.out / 'commands.csv'}")
    return 0


def _live(args: argparse.Namespace) -> int:
    from tiltrack.recording.replay import is_recording

    if is_recording(args.source):
        return _replay(args)
    if args.features_topic or args.box_topic or args.topic:
        raise ParameterError("--features-topic, --box-topic, --topic: for a recording only "
                             "(an MCAP file or a rosbag2 folder)")
    if args.detector is None:
        raise ParameterError("--detector: needed for a video or a camera")
    _require_vision("live")
    if args.mcap is not None:
        _check_mcap(args.mcap)
    from tiltrack.io import text_writer, write_atomically
    from tiltrack.params import Scenario as ScenarioType
    from tiltrack.vision.live import COMMAND_COLUMNS, run_live

    scenario = _resolve(args.scenario) if args.scenario else ScenarioType()
    sinks: list[Any] = []
    made: dict[str, Any] = {}  # by make_sink: the console served, its operator, the frames

    def make_sink(live: ScenarioType) -> Any:
        sink: Any = None
        if args.video is not None:
            from tiltrack.vision.video import VideoSink

            sink = VideoSink(live, args.video)
            sinks.append(sink)
        if args.mcap is not None:  # the source's frames, recorded
            from tiltrack.recording.run import FrameRecorder

            made["frames"] = FrameRecorder(live.camera)
            sink = made["frames"] if sink is None else _both(sink, made["frames"])
        if args.console:  # served once the source's camera and rate are known
            made["served"], made["controller"] = _console(live, ConsoleOptions.of(args), sink)
            sink = made["served"]
        return sink

    def make_controller(live: ScenarioType, camera: Any) -> Any:
        made["served"].attach(camera)
        return made["controller"]

    from tiltrack.control.modes import MODE_NAMES

    def line(row: Any) -> str:
        t, frame, v, w, w_t = row[:5]
        mode = MODE_NAMES[int(row[COMMAND_COLUMNS.index("mode")])]
        seen = "" if math.isfinite(row[COMMAND_COLUMNS.index("x_i_meas")]) else "  (no detection)"
        return (f"t {t:8.3f} s  frame {int(frame):6d}  v {v:+.4f} m/s  w {w:+.4f} rad/s  "
                f"w_t {w_t:+.4f} rad/s  {mode}{seen}")

    def each_frame(row: Any) -> None:  # as it happens, not all at the end
        print(line(row), flush=True)

    wanted = args.video is not None or args.console or args.mcap is not None
    try:
        run = run_live(args.source, args.detector, scenario, args.calibration, args.duration,
                       args.fps, make_sink if wanted else None, progress=args.quiet,
                       make_controller=make_controller if args.console else None,
                       each_frame=None if args.quiet else each_frame)
    finally:
        if "served" in made:
            made["served"].stop()
    for sink in sinks:
        for path in sink.close():
            print(f"wrote {path}")
    buffer = io.StringIO()
    fmt = ["%d" if c in ("frame", "mode", "status") else "%.10g" for c in COMMAND_COLUMNS]
    np.savetxt(buffer, run.commands, delimiter=",", header=",".join(COMMAND_COLUMNS),
               comments="", fmt=fmt)
    write_atomically(args.out, {"commands.csv": text_writer(buffer.getvalue())})
    if args.mcap is not None:  # the commands it sent, on the frames' own odometry: no truth
        from tiltrack.recording.run import run_topics, trace_messages, write_recording

        write_recording(args.mcap, run.scenario, run_topics(True, truth=False),
                        trace_messages(run.scenario, run.trace, made["frames"], truth=False))
        print(f"wrote {args.mcap}")
    rate = np.mean(np.isfinite(run["x_i_meas"])) if run.frames else 0.0
    print(f"live: {run.frames} frames at {run.scenario.simulation.control_rate:g} Hz, "
          f"{args.detector} detections in {100 * rate:.1f} % of them (all frames: live, "
          f"nothing says when the target was in view); wrote "
          f"{args.out / 'commands.csv'}{' (interrupted: the frames done)' if run.interrupted else ''}")
    return EXIT_INTERRUPTED if run.interrupted else 0


def _robustness(out: Path, trials: int) -> None:
    import importlib.util

    import matplotlib

    matplotlib.use("Agg")
    from tiltrack import plotting
    from tiltrack.experiments import robustness as studies
    from tiltrack.io import json_safe, json_writer, write_atomically
    from tiltrack.progress import progress_bar

    writers: dict[str, Any] = {}
    numbers: dict[str, Any] = {}
    names = ("estimator", "noise", "quantization", "singularity", "loss", "occlusion")
    runners: dict[str, Any] = {name: getattr(studies, f"{name}_study") for name in names}
    runners["theorem2"] = lambda: studies.theorem2_study(trials=trials)
    if importlib.util.find_spec("mujoco") is not None:  # the physics extra
        from tiltrack.experiments.physics import physics_study

        runners["physics"] = physics_study
    else:
        print(f"  physics: left out (needs the physics extra: {install_hint('physics')})")
    with progress_bar(len(runners), "robustness", unit="study") as progress:
        for done, (name, run) in enumerate(runners.items(), 1):
            study = run()
            numbers[name] = study.metrics
            figures = {name: getattr(plotting, f"{name}_figure")(study)}
            if name == "theorem2":
                figures["integral"] = plotting.integral_figure(study)
            for fig_name, fig in figures.items():
                writers[f"{fig_name}.png"] = (lambda f: lambda path: f.savefig(
                    path, format="png", dpi=100))(fig)
            progress(done)
            print(f"  {name}: done")
    writers["robustness.json"] = json_writer(json_safe(numbers))
    written = write_atomically(out, writers)
    q = numbers["quantization"]
    print(f"quantization: steady max |x_e| {q['plain']['max_abs_error_px'][0]:.3g} px plain, "
          f"{q['error_feedback']['max_abs_error_px'][0]:.3g} px with error feedback")
    e = numbers["estimator"]
    print(f"estimator: velocity RMS error {e['velocity_error_rms_last_60s_m_s']:.3g} m/s "
          f"(target speed {e['target_speed_m_s']:.3g} m/s)")
    o = numbers["occlusion"]["return_delay_s"]
    short = [i for i, n in enumerate(numbers["occlusion"]["lengths_s"]) if n <= 6.0]
    print("occlusion: tracking again, 1-6 s hidden, at most "
          f"{max(max(row[i] for i in short) for row in o['before']):.2f} s before, "
          f"{max(max(row[i] for i in short) for row in o['after']):.2f} s after")
    n = numbers["noise"]
    print("noise not told: tracking share at the worst noise "
          f"{min(min(row) for row in n['tracking_share']['before']):.2f} before, "
          f"{min(min(row) for row in n['tracking_share']['after']):.2f} after")
    t2 = numbers["theorem2"]["moving"]
    print(f"theorem 2: steady x_e offset {t2['steady_offset_px'][0]:.3g} px plain, "
          f"{t2['steady_offset_with_integral_px'][0]:.3g} px with integral action")
    if "physics" in numbers:
        from tiltrack.experiments.physics import ERROR_SCENARIO, LOSS_SCENARIO

        ph = numbers["physics"]
        rms, lost = ph[ERROR_SCENARIO], ph[LOSS_SCENARIO]
        print(f"physics: paper's path within {1000 * ph['paper']['path_gap_max_m']:.1f} mm of "
              f"the kinematic world's; over the wheels' time constants and the frictions, "
              f"{ERROR_SCENARIO}'s RMS image error {np.min(rms['rms_error_px']):.2f}-"
              f"{np.max(rms['rms_error_px']):.2f} px (kinematic "
              f"{rms['kinematic_rms_error_px']:.2f}), {LOSS_SCENARIO}'s time lost "
              f"{np.min(lost['time_lost_s']):.2f}-{np.max(lost['time_lost_s']):.2f} s "
              f"(kinematic {lost['kinematic_time_lost_s']:.2f})")
    print(f"wrote {len(written)} files to {out}")


def _suite(out: Path, controllers: Sequence[str] | None, seeds: int,
           engine: str | None = None) -> None:
    import importlib.util

    import matplotlib

    matplotlib.use("Agg")
    from tiltrack import plotting
    from tiltrack.experiments import suite
    from tiltrack.io import columns_csv, parquet_writer, text_writer, write_atomically
    from tiltrack.params import CONTROLLER_KINDS
    from tiltrack.progress import progress_bar

    kinds = list(CONTROLLER_KINDS if controllers is None else controllers)
    for kind in kinds:
        if kind not in CONTROLLER_KINDS:
            raise ParameterError(f"--controllers: must be among {', '.join(CONTROLLER_KINDS)} "
                                 f"(got {kind!r})")
    world = _with_world(Scenario(), engine).world.engine  # (the physics extra checked)
    total = len(suite.SUITE) * len(kinds) * seeds
    with progress_bar(total, "suite", unit="trial") as progress:
        rows = suite.run_suite(kinds, seeds, progress=progress, engine=world)
    names, scenarios, mean, spread = suite.summary_table(rows)
    columns = suite.rows_columns(rows)
    report = suite.markdown_report(rows)
    figures: dict[str, Any] = {}
    if importlib.util.find_spec("optuna") is not None:  # the studies extra: the tuned fronts
        with progress_bar(len(kinds), "tuning", unit="controller") as progress:
            objectives, fronts = suite.tuned_fronts(kinds, _tuning_resolve, progress)
        report += "\n" + suite.fronts_report(objectives, fronts)
        figures["tuning_fronts.png"] = plotting.tuning_fronts(objectives, fronts)
    else:
        print(f"suite: no tuned fronts (needs Optuna: {install_hint('studies')})")
    writers: dict[str, Any] = {"suite.csv": text_writer(columns_csv(columns)),
                               "suite.md": text_writer(report)}
    figures |= {"suite_heatmap.png": plotting.suite_heatmap(names, scenarios, mean,
                                                             "rms_error_px"),
                "suite_bars.png": plotting.suite_bars(names, scenarios, mean, spread,
                                                      "rms_error_px")}
    for name, fig in figures.items():
        writers[name] = (lambda f: lambda path: f.savefig(path, format="png", dpi=100))(fig)
    parquet = parquet_writer(columns)
    if parquet is None:
        print("suite: no Parquet table (needs pyarrow: pip install 'tiltrack[studies]')")
    else:
        writers["suite.parquet"] = parquet
    written = write_atomically(out, writers)
    print(f"suite: {len(rows)} trials, {len(kinds)} controllers x {len(scenarios)} scenarios "
          f"x {seeds} seeds; wrote {len(written)} files to {out}")


def _tuning_resolve(name: str) -> Scenario:
    """A tuning spec's scenario: "tuning" is the suite's tuning scenario, else a built-in name
    or a file."""
    from tiltrack.experiments.suite import tuning_resolve

    return tuning_resolve(name, _resolve)


def _tune(args: argparse.Namespace) -> None:
    import dataclasses
    import json

    import matplotlib

    matplotlib.use("Agg")
    from tiltrack import plotting
    from tiltrack.experiments import tuning
    from tiltrack.io import (
        columns_csv,
        json_safe,
        json_writer,
        parquet_writer,
        text_writer,
        write_atomically,
    )
    from tiltrack.progress import progress_bar
    from tiltrack.scenario import scenario_to_toml
    from tiltrack.sim.layout import METRIC_COLUMNS

    try:
        import optuna  # noqa: F401
    except ImportError:
        raise ParameterError(f"tune: needs Optuna ({install_hint('studies')})") from None
    # (A file as given, else a shipped name; the whole spec checked before any work.)
    spec = tuning.load_spec(tuning.shipped_spec(args.spec), _tuning_resolve)
    if args.trials is not None:
        spec = dataclasses.replace(spec, trials=args.trials)
    if not args.in_process:
        try:
            import dask.distributed  # noqa: F401
        except ImportError:
            raise ParameterError("tune: needs Dask (pip install 'tiltrack[studies]'), or "
                                 "--in-process") from None
    with progress_bar(spec.trials, "tune", unit="candidate") as progress:
        study = tuning.run_tuning(spec, args.out, args.scheduler, args.workers, args.in_process,
                                  progress)
    table = tuning.trial_table(spec, study)

    def means(row: Any) -> dict[str, float]:
        return dict(zip(METRIC_COLUMNS, map(float, row[:len(METRIC_COLUMNS)]), strict=True))

    defaults = tuning.default_values(spec)
    default = None if defaults is None else means(tuning.score(spec, [defaults])[0])
    default_held = (None if defaults is None or not spec.held_out
                    else means(tuning.score(spec, [defaults], held_out=True)[0]))
    found = tuning.best_scenario(spec, study)
    summary: dict[str, Any] = {"spec": spec.name, "controller": spec.kind,
                               "candidates": len(table["trial"]), "sampler": spec.sampler,
                               "objectives": list(spec.objectives),
                               "default": {"gains": defaults, "search": default,
                                           "held_out": default_held},
                               "importances": tuning.importances(spec, study)}
    writers: dict[str, Any] = {"trials.csv": text_writer(columns_csv(table))}
    parquet = parquet_writer(table)
    if parquet is not None:
        writers["trials.parquet"] = parquet
    fig = plotting.tuning_front(spec, table, default)
    writers["front.png"] = lambda p: fig.savefig(p, format="png", dpi=100)
    if found is not None:
        scenario, values = found
        search = means(tuning.score(spec, [values])[0])
        held_out = (means(tuning.score(spec, [values], held_out=True)[0]) if spec.held_out
                    else None)
        summary["best"] = {"gains": values, "controller": {
            g.key: list(getattr(scenario.controller, g.key)) for g in spec.gains},
            "search": search, "held_out": held_out}
        writers["best.toml"] = text_writer(scenario_to_toml(dataclasses.replace(
            scenario, name=f"{spec.name}_best")))
    writers["summary.json"] = json_writer(json_safe(summary))
    written = write_atomically(args.out, writers)
    line = f"tune: {len(table['trial'])} candidates of {spec.kind} ({spec.sampler})"
    if found is not None:
        first = spec.objectives[0]
        line += (f"; best {json.dumps({k: round(v, 4) for k, v in found[1].items()})}: {first} "
                 f"{summary['best']['search'][first]:.4g} on the search's seeds")
        if summary["best"]["held_out"] is not None:
            line += f", {summary['best']['held_out'][first]:.4g} on {spec.held_out} held out"
    else:
        line += "; no candidate met the constraints"
    print(f"{line}; wrote {len(written)} files to {args.out}")


def _sweep(args: argparse.Namespace) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from tiltrack import plotting
    from tiltrack.experiments import sweep
    from tiltrack.io import columns_csv, parquet_writer, text_writer, write_atomically
    from tiltrack.progress import progress_bar

    spec = sweep.load_spec(sweep.shipped_spec(args.spec), _resolve)  # every point checked before any work
    if not args.in_process:
        try:
            import dask.distributed  # noqa: F401
        except ImportError:
            raise ParameterError("sweep: needs Dask (pip install 'tiltrack[studies]'), or "
                                 "--in-process") from None
    total = len(sweep.sweep_points(spec)) * spec.trials
    with progress_bar(total, "sweep", unit="trial") as progress:
        rows = sweep.run_sweep(spec, args.out, args.scheduler, args.workers, args.in_process,
                               progress)
    points, mean, success = sweep.point_means(spec, rows, spec.metric)
    columns: dict[str, Any] = {"trial": rows["trial"].tolist(), "point": rows["point"].tolist()}
    for k, axis in enumerate(spec.axes):
        columns[axis.key] = [points[p][k] for p in rows["point"]]
    for name in (rows.dtype.names or ())[2:]:  # the drawn errors, then the metrics
        columns[name] = rows[name].tolist()
    fig = plotting.sweep_maps(spec, points, mean, success)
    writers: dict[str, Any] = {
        "trials.csv": text_writer(columns_csv(columns)),
        "maps.png": lambda path: fig.savefig(path, format="png", dpi=100)}
    parquet = parquet_writer(columns)
    if parquet is not None:
        writers["trials.parquet"] = parquet
    written = write_atomically(args.out, writers)
    print(f"sweep: {len(rows)} trials at {len(points)} points; success rate "
          f"{np.mean(success):.3f}; wrote {len(written)} files to {args.out}")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="tiltrack", description=__doc__.split("\n")[0])
    parser.add_argument("--version", action="version", version=f"tiltrack {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    paper = sub.add_parser("paper", help="run the paper's experiment (Table I, Fig. 5)")
    paper.add_argument("--out", required=True, type=Path, help="output folder")
    run = sub.add_parser("run", help="run a scenario file")
    run.add_argument("scenario", help="a scenario TOML file, or a built-in name")
    run.add_argument("--out", required=True, type=Path, help="output folder")
    run.add_argument("--vision", choices=vision_detectors(),
                     help="see through rendered frames and this detector (overrides [vision])")
    run.add_argument("--world", choices=list(WORLD_ENGINES),
                     help="the world the robot moves in (overrides [world] engine)")
    run.add_argument("--video", type=Path, help="write the camera's view with an overlay "
                     "(.mp4, or a lossless .avi)")
    run.add_argument("--gif", type=Path, help="write the start of the run as an animated GIF")
    run.add_argument("--gif-seconds", type=GIF_SECONDS, default=8.0,
                     help="how much of the run the GIF shows [s] (default 8)")
    _add_console_arguments(run)  # (--console runs at real time)
    run.add_argument("--raw", action="store_true",
                     help="the video without the overlay (a .avi replays exactly in `live`)")
    run.add_argument("--mcap", type=Path, help="write the run as ROS 2 messages in an MCAP "
                     "file (Foxglove, rosbags; the recording extra)")
    live = sub.add_parser("live", help="run the detector and the controller on a video source")
    live.add_argument("--source", required=True, help="a video file, a camera index, or a "
                      "recording (an MCAP file or a rosbag2 folder) to replay")
    live.add_argument("--detector", choices=list(DETECTORS),
                      help="the detector (needed for a video or a camera)")
    live.add_argument("--features-topic", help="replay a recording's stamped features "
                      "(geometry_msgs/PointStamped) from this topic")
    live.add_argument("--box-topic", help="replay a recording's boxes "
                      "(sensor_msgs/RegionOfInterest) from this topic")
    live.add_argument("--topic", action="append", default=[], metavar="ROLE=NAME",
                      help="a recording's topic for a role: image, odom, joint_states, cmd_vel")
    live.add_argument("--calibration", type=Path, help="OpenCV calibration file (YAML or XML)")
    live.add_argument("--scenario", help="scenario file or built-in name for the controller, "
                      "the camera and the initial pose (default: the defaults)")
    live.add_argument("--duration", type=SECONDS, help="seconds to run (needed for a camera)")
    live.add_argument("--fps", type=FRAME_RATE, help="frame rate, when the source does not say")
    live.add_argument("--out", required=True, type=Path, help="output folder (commands.csv)")
    live.add_argument("--video", type=Path, help="write the view with the overlay (.mp4)")
    live.add_argument("--mcap", type=Path, help="write the run as ROS 2 messages in an MCAP "
                      "file, frames included (Foxglove, rosbags; the recording extra)")
    live.add_argument("--quiet", action="store_true", help="no line per frame on stdout")
    _add_console_arguments(live)  # (a file's frames then come at their own rate)
    vis = sub.add_parser("vision", help="vision tools (the vision extra)")
    vis_sub = vis.add_subparsers(dest="tool", required=True)
    pick = vis_sub.add_parser("pick-colour", help="print the [vision] lines that select the "
                              "ball's colour inside a box")
    pick.add_argument("--source", required=True, help="an image or a video file")
    pick.add_argument("--frame", type=FRAME_INDEX, default=0, help="the video's frame (default 0)")
    pick.add_argument("--box", required=True, help="X,Y,W,H [px]: a box around the ball")
    frame = vis_sub.add_parser("frame", help="write a frame of an image or a video, with a "
                               "pixel grid to read pick-colour's box off")
    frame.add_argument("--source", required=True, help="an image or a video file")
    frame.add_argument("--frame", type=FRAME_INDEX, default=0,
                       help="the video's frame (default 0)")
    frame.add_argument("--out", required=True, type=Path, help="the picture (.png or .jpg)")
    frame.add_argument("--no-grid", action="store_true", help="the frame as it is")
    cal = sub.add_parser("calibrate", help="calibrate a camera from views of a chessboard "
                         "or a ChArUco board (the vision extra)")
    cal.add_argument("--source", required=True, help="a folder of images, a video file or a "
                     "camera index")
    cal.add_argument("--board", required=True, help="COLSxROWS: a chessboard's inner corners, "
                     "or a ChArUco board's squares")
    cal.add_argument("--square", required=True, type=SQUARE_SIDE, help="a square's side [m]")
    cal.add_argument("--charuco", action="store_true", help="a ChArUco board (dictionary "
                     "5x5_100, markers 0.7 of a square)")
    cal.add_argument("--stride", type=STRIDE, default=1, help="use every N-th frame (default 1)")
    cal.add_argument("--free-k3", action="store_true", help="fit the third radial distortion "
                     "coefficient too (held at 0 by default, as ROS's camera_calibration does)")
    cal.add_argument("--out", required=True, type=Path, help="the calibration file (.yaml, "
                     "or .xml), as `live --calibration` reads it")
    rob = sub.add_parser("robustness", help="run the robustness studies (figures, numbers)")
    rob.add_argument("--out", required=True, type=Path, help="output folder")
    rob.add_argument("--trials", type=TRIALS, default=8,
                     help="seeded trials per cell of the Theorem 2 maps (default 8)")
    su = sub.add_parser("suite", help="every controller on the benchmark suite's scenarios")
    su.add_argument("--controllers", nargs="+", default=None, metavar="KIND",
                    help="controller kinds (default: all: "
                    + "; ".join(f"{k}, {e.summary}" for k, e in CONTROLLERS.items()) + ")")
    su.add_argument("--seeds", type=TRIALS, default=4,
                    help="seeded trials per controller and scenario (default 4)")
    su.add_argument("--world", choices=list(WORLD_ENGINES),
                    help="the world every trial runs in (default kinematic)")
    su.add_argument("--out", required=True, type=Path, help="output folder")
    sw = sub.add_parser("sweep", help="a Monte Carlo sweep over scenario keys, on Dask")
    sw.add_argument("spec", help="the sweep spec (TOML), or the name of one that ships: "
                    "gain_by_fx_error, theorem2_map, theorem2_map_integral")
    sw.add_argument("--out", required=True, type=Path, help="output folder (a rerun resumes)")
    sw.add_argument("--scheduler", help="address of a running Dask scheduler (default: a "
                    "local cluster, one worker per core)")
    sw.add_argument("--workers", type=WORKERS, help="the local cluster's workers")
    sw.add_argument("--in-process", action="store_true", help="no Dask: the chunks here")
    tu = sub.add_parser("tune", help="a controller's gains tuned by Optuna, on Dask")
    tu.add_argument("spec", help="the tuning spec (TOML), or the name of one that ships: "
                    "ibvs_tuning, pbvs_tuning, pid_tuning, tsai_song_tuning")
    tu.add_argument("--out", required=True, type=Path, help="output folder (its study.log: a "
                    "rerun resumes)")
    tu.add_argument("--trials", type=BUDGET, help="the budget, in candidates (default: the "
                    "spec's)")
    tu.add_argument("--scheduler", help="address of a running Dask scheduler (default: a "
                    "local cluster, one worker per core)")
    tu.add_argument("--workers", type=WORKERS, help="the local cluster's workers")
    tu.add_argument("--in-process", action="store_true", help="no Dask: the candidates here")
    ros = sub.add_parser("ros", help="ROS 2 nodes (the ros extra); ROS arguments follow "
                         "--ros-args")
    ros_sub = ros.add_subparsers(dest="node", required=True)
    ros_args = ("--ros-args ...: everything after it goes to the node (rclpy): remappings "
                "-r from:=to, parameters -p name:=value, --params-file F.yaml")
    ctl = ros_sub.add_parser("controller", epilog=ros_args,
                             help="the tracking controller on a robot's topics")
    ctl.add_argument("--scenario", default="paper", help="scenario file or built-in name for "
                     "the controller's defaults (default: paper)")
    ctl.add_argument("--detector", choices=list(DETECTORS),
                     help="detect in camera/image_raw instead of reading target/roi")
    ctl.add_argument("--duration", type=SECONDS, help="wall seconds to run (default: until "
                     "interrupted)")
    ctl.add_argument("--calibration", type=Path, help="OpenCV calibration file (YAML or XML) "
                     "for the intrinsics (a CameraInfo on camera_info replaces them)")
    ctl.add_argument("--stats", type=Path, help="write the step latency statistics (JSON)")
    ctl.add_argument("--record", type=Path, help="record what the node receives and sends in "
                     "an MCAP file (the recording extra), written when it stops")
    rsim = ros_sub.add_parser("sim", epilog=ros_args,
                              help="a scenario's world, publishing what a robot would")
    rsim.add_argument("scenario", help="a scenario TOML file, or a built-in name")
    rsim.add_argument("--rate-factor", type=RATE_FACTOR, default=1.0,
                      help="simulated seconds per wall second (default 1: real time)")
    rsim.add_argument("--lockstep", action="store_true",
                      help="wait for the controller's answer every period (as fast as it goes)")
    rsim.add_argument("--duration", type=SECONDS, help="simulated seconds (overrides the "
                      "scenario's)")
    rsim.add_argument("--vision", choices=vision_detectors(),
                      help="see through rendered frames and this detector (overrides [vision])")
    rsim.add_argument("--world", choices=list(WORLD_ENGINES),
                      help="the world the robot moves in (overrides [world] engine)")
    rsim.add_argument("--image", action="store_true", help="publish the rendered frames on "
                      "camera/image_raw")
    rsim.add_argument("--tilt-command", choices=["velocity", "position", "ros2_control"],
                      help="how the controller commands the tilt (its tilt_command; default "
                      "velocity)")
    rsim.add_argument("--tilt-topic", help="the ros2_control command's topic (its "
                      "tilt_command_topic)")
    rsim.add_argument("--tilt-interface", choices=["velocity", "position"],
                      help="what the ros2_control command holds (its tilt_command_interface)")
    rsim.add_argument("--out", type=Path, help="folder for trace.csv and summary.json")
    rsim.add_argument("--mcap", type=Path, help="write the run as ROS 2 messages in an MCAP "
                      "file (the recording extra)")
    rsim.add_argument("--wait", type=WAIT_SECONDS, default=30.0, help="wall seconds to wait for a "
                      "controller to listen before starting (default 30; 0: start at once)")
    soak = ros_sub.add_parser("soak", help="the controller and the simulator in lock step for "
                              "a long run of robot time: memory, steps missed, latency")
    soak.add_argument("scenario", nargs="?", default="paper",
                      help="the world: a scenario file or a built-in name (default paper)")
    soak.add_argument("--duration", type=SECONDS, default=3600.0,
                      help="seconds of robot time (default 3600)")
    soak.add_argument("--window", type=SECONDS, default=600.0,
                      help="the latency windows' length [s of robot time] (default 600)")
    soak.add_argument("--out", type=Path, help="folder for soak.json")
    rcon = ros_sub.add_parser("console", epilog=ros_args, help="the remote console on a controller node's "
                              "topics and parameters (the console extra)")
    rcon.add_argument("--scenario", help="the controller's scenario: its camera, set point "
                      "and gains, as the console starts knowing them (default: the defaults)")
    rcon.add_argument("--controller-node", default="tiltrack_controller",
                      help="the controller node's name (default tiltrack_controller)")
    rcon.add_argument("--video", action="store_true", help="show camera/image_raw (the "
                      "vision extra)")
    rcon.add_argument("--duration", type=SECONDS, help="wall seconds to run (default: until "
                      "interrupted)")
    _add_console_arguments(rcon, switch=False)
    wor = sub.add_parser("world", help="the physics world's tools (the physics extra)")
    wor_sub = wor.add_subparsers(dest="tool", required=True)
    export = wor_sub.add_parser("export", help="write a scenario's robot, camera, target and "
                                "floor as a MuJoCo model (MJCF)")
    export.add_argument("name", help="a built-in name or a scenario file")
    export.add_argument("--out", required=True, type=Path, help="the model file (.xml)")
    sub.add_parser("scenarios", help="list the built-in scenarios")
    show = sub.add_parser("show", help="print a scenario's resolved TOML")
    show.add_argument("name", help="a built-in name or a scenario file")
    return parser


def _ros(args: argparse.Namespace, ros_args: Sequence[str]) -> int:
    import dataclasses

    try:
        from tiltrack.ros import main as ros_main
    except ImportError as exc:
        raise ParameterError(f"ros: needs the ros extra ({install_hint('ros')}): {exc}"
                             ) from exc
    if args.node == "controller":
        if args.detector is not None:
            _require_vision("--detector")
        intrinsics = None
        if args.calibration is not None:
            _require_vision("--calibration")
            from tiltrack.vision.live import calibration_intrinsics

            intrinsics = calibration_intrinsics(args.calibration)
        from tiltrack.control.settings import limits_given
        from tiltrack.scenario import scenario_from_dict, scenario_table

        if args.record is not None:
            _require_recording("--record")
            if not args.record.resolve().parent.is_dir():
                raise ParameterError(f"--record: no folder for {str(args.record)!r}")
        table, name = scenario_table(args.scenario)
        ros_main.run_controller(scenario_from_dict(table, default_name=name), args.detector,
                                args.duration, args.stats, ros_args, intrinsics,
                                limits_given(table), args.record)
        return 0
    if args.node == "console":
        from tiltrack.params import Scenario as ScenarioType

        if args.video:
            _require_vision("--video")
        options = ConsoleOptions.of(args)

        def serve_console(operator: Any) -> Any:
            return _serve_console(operator, options)

        ros_main.run_console(_resolve(args.scenario) if args.scenario else ScenarioType(),
                             serve_console, args.video, args.controller_node, args.duration,
                             ros_args)
        return 0
    if args.node == "soak":
        return _ros_soak(args)
    scenario = _with_world(_resolve(args.scenario), args.world)
    if args.vision is not None:
        scenario = _with_vision(scenario, args.vision)
    if scenario.vision.detector != "none" or args.image:
        _require_vision("--image" if args.image else "vision.detector")
    if args.duration is not None:
        scenario = dataclasses.replace(scenario, simulation=dataclasses.replace(
            scenario.simulation, duration=args.duration))
    if args.out is not None and not args.out.resolve().parent.is_dir():
        raise ParameterError(f"--out: no folder for {str(args.out)!r}")
    if args.mcap is not None:
        _check_mcap(args.mcap)
    from tiltrack.control.settings import NodeSettings

    given = {"tilt_command": args.tilt_command, "tilt_command_topic": args.tilt_topic,
             "tilt_command_interface": args.tilt_interface}
    tilt = NodeSettings(**{k: v for k, v in given.items() if v is not None})  # its defaults
    return ros_main.run_sim(scenario, args.rate_factor, args.lockstep, args.image, args.out,
                            args.wait, ros_args, tilt, args.mcap)


def _ros_soak(args: argparse.Namespace) -> int:
    from tiltrack.ros.soak import run_ros_soak

    if args.out is not None and not args.out.resolve().parent.is_dir():
        raise ParameterError(f"--out: no folder for {str(args.out)!r}")
    report = run_ros_soak(_resolve(args.scenario), args.duration, args.out, args.window)
    growth = report["memory_growth_after_first_sample_mb"]
    print(f"ros soak: {report['robot_s']:g} s of robot time in {report['wall_s']:.0f} s "
          f"(x{report['real_time_factor']:.1f} real time); {report['steps']} steps, "
          f"{report['missed_answers']} missed, {report['extrapolated_steps']} extrapolated")
    print(f"  memory after the first minute: simulator {growth['simulator_mb']:+.2f} MB, "
          f"controller {growth['controller_mb']:+.2f} MB")
    for w in report["latency_windows"]:
        print(f"  {w['start_s']:6.0f}-{w['end_s']:.0f} s: step latency median "
              f"{w['median_ms']:.3f} ms, p99 {w['p99_ms']:.3f} ms, CPU time median "
              f"{w['cpu_median_ms']:.3f} ms ({w['steps']} steps)")
    if args.out is not None:
        print(f"wrote {args.out / 'soak.json'}")
    return 0 if report["missed_answers"] == 0 else 1


COMPILE_TIME = "45-90 s"
"""How long compiling the fused loop takes on the project's 2-core machine, an empty kernel
cache: `tiltrack paper` took 43 s one day and 91 s another (the kernels by phase, for a run
through a camera, 39 s and 67 s more)."""


def _compile_notice(args: argparse.Namespace) -> None:
    """Say so before a first compile: a command otherwise sits silent for a minute."""
    command = args.command
    if command not in ("paper", "run", "live", "robustness", "suite", "sweep", "ros"):
        return
    from tiltrack.control import controller
    from tiltrack.sim import loop

    if command == "ros" and args.node == "console":
        return
    if command == "ros" and args.node == "controller":
        cached = controller.kernels_cached()
    elif command in ("live", "ros") or (command == "run" and (
            args.console or args.vision not in (None, "none") or args.world == "mujoco"
            or args.video is not None or args.gif is not None)):
        cached = loop.kernels_cached(phases=True)  # (a scenario's own [vision] or [world]
        # may ask for them too: a run from a file then compiles without this line)
    else:
        cached = loop.kernels_cached(phases=False)
    if command in ("run", "live") and args.console:  # its operator's own step, compiled first
        cached = cached and controller.kernels_cached()
    if not cached:
        print(f"tiltrack: compiling the kernels (once, {COMPILE_TIME})",
              file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `tiltrack` command; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    # Everything from --ros-args on belongs to rclpy (remappings, parameters).
    ros_args: list[str] = []
    if "--ros-args" in argv:
        at = argv.index("--ros-args")
        argv, ros_args = argv[:at], argv[at:]
    try:
        args = _parser().parse_args(argv)
    except SystemExit as stop:  # --help (0), or a bad argument in one line (2)
        return stop.code if isinstance(stop.code, int) else EXIT_BAD_INPUT
    try:
        _compile_notice(args)
        if args.command == "paper":
            from tiltrack.scenario import load_builtin

            return _run_and_write(load_builtin("paper"), args.out)
        elif args.command == "run":
            scenario = _resolve(args.scenario)
            if args.vision is not None:
                scenario = _with_vision(scenario, args.vision)
            scenario = _with_world(scenario, args.world)
            console = ConsoleOptions.of(args) if args.console else None
            return _run_and_write(scenario, args.out, args.video, args.gif, args.raw,
                                  args.gif_seconds, console, args.mcap)
        elif args.command == "live":
            return _live(args)
        elif args.command == "vision":
            _vision(args)
        elif args.command == "calibrate":
            _calibrate(args)
        elif args.command == "world":
            _world(args)
        elif args.command == "robustness":
            _robustness(args.out, args.trials)
        elif args.command == "suite":
            _suite(args.out, args.controllers, args.seeds, args.world)
        elif args.command == "sweep":
            _sweep(args)
        elif args.command == "tune":
            _tune(args)
        elif args.command == "ros":
            return _ros(args, ros_args)
        elif args.command == "scenarios":
            from tiltrack.scenario import builtin_names, load_builtin

            for name in builtin_names():
                print(f"{name:18s} {load_builtin(name).description}")
        elif args.command == "show":
            from tiltrack.scenario import scenario_to_toml

            print(scenario_to_toml(_resolve(args.name)), end="")
    except ParameterError as exc:
        print(f"tiltrack: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:  # one that no command turned into partial results
        print("tiltrack: interrupted; nothing written", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


if __name__ == "__main__":
    sys.exit(main())
