"""A recording replayed through the controller: what it would have sent, step by step.

A recording is an MCAP file or a rosbag2 folder (MCAP or sqlite3 storage), read by `rosbags`
(its messages decoded with the schemas they were recorded with). It is read in recorded time,
as a controller node would have received it: each detection (a stamped features message, or a
box) is one control step at its log time, with the odometry and the tilt at its capture stamp
interpolated between the messages received before it (`tiltrack.geometry.interpolate_history`)
and the newest of each as now. The commands are those the controller would have sent; where
the recording has `cmd_vel`, each step's recorded command is set beside them.
"""

import dataclasses
import math
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from tiltrack.control.controller import ControllerStepper
from tiltrack.control.settings import TILT_JOINT
from tiltrack.geometry import interpolate_history, paper_pose_from_ros, yaw_from_quaternion
from tiltrack.model.projection import features_from_box_edges
from tiltrack.params import ParameterError, Scenario
from tiltrack.recording.messages import seconds_from_stamp
from tiltrack.recording.run import SCENARIO_METADATA

__all__ = ["DEFAULT_TOPICS", "REPLAY_COLUMNS", "SCENARIO_METADATA", "Replay", "is_recording",
           "read_scenario", "replay"]

DEFAULT_TOPICS: dict[str, str] = {
    "image": "/camera/image_raw/compressed",
    "odom": "/odom",
    "joint_states": "/joint_states",
    "cmd_vel": "/cmd_vel",
    "features": "/target/features",
    "box": "/target/roi",
}
"""The topics a replay reads, by role (`--topic ROLE=NAME` maps another name)."""

TYPES: dict[str, tuple[str, ...]] = {
    "image": ("sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image"),
    "odom": ("nav_msgs/msg/Odometry",),
    "joint_states": ("sensor_msgs/msg/JointState",),
    "cmd_vel": ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"),
    "features": ("geometry_msgs/msg/PointStamped",),
    "box": ("sensor_msgs/msg/RegionOfInterest",),
}
"""The message types each role takes."""

REPLAY_COLUMNS = ("t", "v", "w", "w_t", "mode", "status", "x_i_meas", "y_i_meas", "d_x_meas",
                  "si", "recorded_v", "recorded_w")
"""Columns of a replay's commands (recorded_*: the recording's cmd_vel at the step; NaN
without one)."""

_HISTORY = 256  # odometry and tilt samples kept for the capture-time lookup, as the node keeps


@dataclasses.dataclass(frozen=True)
class Replay:
    """A replay's result.

    Attributes
    ----------
    commands : ndarray, shape (n, len(REPLAY_COLUMNS))
        One row a step.
    scenario : Scenario
        The controller's.
    source : str
        What was replayed: 'features', 'box' or 'image'.
    skipped : int
        Detections before the first odometry or tilt, not stepped (as a node skips them).
    """

    commands: np.ndarray
    scenario: Scenario
    source: str
    skipped: int = 0

    def __getitem__(self, name: str) -> np.ndarray:
        """One column by name (`REPLAY_COLUMNS`)."""
        column: np.ndarray = self.commands[:, REPLAY_COLUMNS.index(name)]
        return column


def is_recording(source: str | Path) -> bool:
    """Whether a source names a recording: an MCAP file, a rosbag2 sqlite3 file, or a rosbag2
    folder (its metadata.yaml).

    Parameters
    ----------
    source : str or Path

    Returns
    -------
    bool
    """
    path = Path(source)
    return path.suffix in (".mcap", ".db3") or (path.is_dir() and
                                                 (path / "metadata.yaml").exists())


def _open(path: Path) -> Any:
    from rosbags.highlevel import AnyReader

    from tiltrack.recording.messages import typestore

    if not path.exists():
        raise ParameterError(f"--source: no such file or folder {str(path)!r}")
    try:
        reader = AnyReader([path], default_typestore=typestore())
        reader.open()
    except Exception as exc:  # rosbags' errors for an unreadable bag are of many kinds
        raise ParameterError(f"--source: not a readable recording {str(path)!r} "
                             f"({type(exc).__name__}: {exc})") from exc
    return reader


def read_scenario(path: str | Path) -> Scenario | None:
    """The scenario a run's MCAP recording carries (`SCENARIO_METADATA`), or None.

    Parameters
    ----------
    path : str or Path
        An MCAP file (a rosbag2 folder carries none).

    Returns
    -------
    Scenario or None
    """
    source = Path(path)
    if source.is_dir() or source.suffix != ".mcap":
        return None
    import tomllib

    from mcap.reader import make_reader

    from tiltrack.scenario import scenario_from_dict

    text = None
    try:
        with source.open("rb") as stream:
            for record in make_reader(stream).iter_metadata():
                if record.name == SCENARIO_METADATA and "scenario" in record.metadata:
                    text = record.metadata["scenario"]
    except Exception:  # a truncated or foreign file: the replay's reader says so
        return None
    return None if text is None else scenario_from_dict(tomllib.loads(text))


def _messages(reader: Any, topics: Mapping[str, str]) -> Iterator[tuple[int, str, Any]]:
    """(log time [ns], role, message) in log-time order, for the roles the recording has."""
    by_topic = {name: role for role, name in topics.items()}
    connections = [c for c in reader.connections if c.topic in by_topic]
    for connection in connections:
        role = by_topic[connection.topic]
        if connection.msgtype not in TYPES[role]:
            option = {"features": "--features-topic ", "box": "--box-topic "}.get(
                role, f"--topic {role}=")
            raise ParameterError(f"{option}{connection.topic}: a {connection.msgtype}, "
                                 f"expected {' or '.join(TYPES[role])}")
    try:
        for connection, log_time, raw in reader.messages(connections=connections):
            yield log_time, by_topic[connection.topic], reader.deserialize(raw,
                                                                          connection.msgtype)
    except ParameterError:
        raise
    except Exception as exc:
        raise ParameterError(f"--source: the recording cannot be read to its end "
                             f"({type(exc).__name__}: {exc})") from exc


_DECODERS = 2  # threads that decode the frames ahead (OpenCV lets go of the GIL to decode)
_AHEAD = 8  # frames decoded ahead of the step: their decoding overlaps the detector's work


def _decoding_ahead(messages: Iterator[tuple[int, str, Any]], pool: ThreadPoolExecutor,
                    decode: Callable[[Any], Any]) -> Iterator[tuple[int, str, Any]]:
    """The messages in their order, each image with its decoding's future beside it (as a
    pair), started up to `_AHEAD` images before it is reached. Decoding is the replay's largest cost, and is
    the same whatever came before (the detector, which keeps a track, stays in order)."""
    waiting: deque[tuple[int, str, Any]] = deque()
    images = 0
    for log_time, role, msg in messages:
        if role == "image":
            msg = (msg, pool.submit(decode, msg))
            images += 1
        waiting.append((log_time, role, msg))
        while images > _AHEAD or (waiting and waiting[0][1] != "image"):
            item = waiting.popleft()
            images -= item[1] == "image"
            yield item
    yield from waiting


def _on_grid(t: float, dt: float) -> tuple[float, int | None]:
    """A stamp read on the control period's grid where it is within the nanosecond its
    rounding costs (a run's recording: its steps are k dt, stamped to the nanosecond), with its
    step number; any other stamp (a robot's free-running clock) as it is, with None."""
    k = round(t / dt)
    if abs(t - k * dt) <= 1e-9:
        return k * dt, k
    return t, None


def _tilt(msg: Any, joint: str) -> float | None:
    names = list(msg.name)
    if joint not in names or len(msg.position) <= names.index(joint):
        return None
    return float(msg.position[names.index(joint)])


def replay(path: str | Path, scenario: Scenario, source: str = "features",
           topics: Mapping[str, str] | None = None, tilt_joint: str = TILT_JOINT,
           detector: str | None = None) -> Replay:
    """Replay a recording's detections through the controller.

    Parameters
    ----------
    path : str or Path
        An MCAP file or a rosbag2 folder.
    scenario : Scenario
        The controller's (its camera's principal point reads the boxes; its sensing latency
        dates them).
    source : str
        'features': the stamped sub-pixel features (`geometry_msgs/PointStamped`, stamped at
        their capture; NaN: no detection); 'box': the boxes (`sensor_msgs/RegionOfInterest`,
        whole pixels; empty: no detection), captured the scenario's sensing latency before
        their log time; 'image': the frames (`sensor_msgs/CompressedImage` or `Image`, stamped
        at their capture) through `detector` (the vision extra).
    topics : mapping, optional
        Role -> topic over `DEFAULT_TOPICS`.
    tilt_joint : str
        The tilt's joint in `joint_states`.
    detector : str, optional
        With 'image': the detector (`tiltrack.detectors.DETECTORS`), on the scenario's camera
        and vision settings.

    Returns
    -------
    Replay

    Raises
    ------
    ParameterError
        A missing or unreadable recording, a topic of another type, no detections, or no
        odometry or tilt before any of them: one line each.
    """
    if source not in ("features", "box", "image"):
        raise ParameterError(f"source: must be 'features', 'box' or 'image' (got {source!r})")
    found: Any = None
    if source == "image":
        if detector is None:
            raise ParameterError("--detector: needed to replay a recording's images")
        from tiltrack.recording.images import frame_from_compressed, frame_from_image
        from tiltrack.vision.detect import features_from_detection, make_detector

        seeing = make_detector(detector, scenario.camera, scenario.vision)

        def decoded(msg: Any) -> np.ndarray:
            return frame_from_compressed(msg) if hasattr(msg, "format") else frame_from_image(msg)

        def found(frame: Any) -> np.ndarray | None:
            try:
                frame = frame.result()  # decoded ahead, on the pool's threads
            except ValueError as exc:
                raise ParameterError(f"--topic image={wanted['image']}: {exc}") from exc
            hit = seeing.detect(frame)
            return None if hit is None else np.array(
                features_from_detection(hit, scenario.camera.cx, scenario.camera.cy))
    wanted = {**DEFAULT_TOPICS, **(topics or {})}
    wanted = {role: name for role, name in wanted.items()
              if role in ("odom", "joint_states", "cmd_vel", source)}
    reader = _open(Path(path))
    cam, dt = scenario.camera, scenario.simulation.dt
    latency = scenario.sensing.latency_frames * dt
    stepper = ControllerStepper(scenario)
    odom: deque[tuple[float, float, float, float]] = deque(maxlen=_HISTORY)
    tilt: deque[tuple[float, float]] = deque(maxlen=_HISTORY)
    rows: list[list[float]] = []
    recorded: dict[int, tuple[float, float]] = {}
    t_last: float | None = None
    k_last: int | None = None
    skipped = 0  # detections before the first odometry or tilt
    seen = {role: 0 for role in wanted}
    pool = ThreadPoolExecutor(max_workers=_DECODERS) if source == "image" else None
    try:
        messages = _messages(reader, wanted)
        for log_time, role, msg in (messages if pool is None else
                                    _decoding_ahead(messages, pool, decoded)):
            seen[role] += 1
            if role == "odom":
                q = msg.pose.pose.orientation
                yaw = float(yaw_from_quaternion(np.array([q.x, q.y, q.z, q.w])))
                z, x, theta = paper_pose_from_ros(msg.pose.pose.position.x,
                                                  msg.pose.pose.position.y, yaw)
                odom.append((_on_grid(seconds_from_stamp(msg.header.stamp), dt)[0], float(z), float(x),
                             float(theta)))
            elif role == "joint_states":
                phi = _tilt(msg, tilt_joint)
                if phi is not None:
                    tilt.append((_on_grid(seconds_from_stamp(msg.header.stamp), dt)[0], phi))
            elif role == "cmd_vel":
                twist = getattr(msg, "twist", msg)
                recorded.setdefault(log_time, (float(twist.linear.x), float(twist.angular.z)))
            else:
                t, k = _on_grid(log_time * 1e-9, dt)
                features: np.ndarray | None
                if role == "features":
                    features = np.array([msg.point.x, msg.point.y, msg.point.z])
                    capture = _on_grid(seconds_from_stamp(msg.header.stamp), dt)[0]
                elif role == "image":
                    msg, frame = msg  # (_decoding_ahead: the message and its frame)
                    features = found(frame)
                    capture = _on_grid(seconds_from_stamp(msg.header.stamp), dt)[0]
                else:
                    features = None if msg.width == 0 or msg.height == 0 else np.array(
                        features_from_box_edges(float(msg.x_offset), float(msg.y_offset),
                                                float(msg.width), float(msg.height), cam.cx,
                                                cam.cy))
                    capture = _on_grid(max(0.0, t - latency), dt)[0]
                if not odom or not tilt:  # as a node does: no step without them yet
                    skipped += 1
                    continue
                pose = (*interpolate_history(odom, capture, angle=2),
                        *interpolate_history(tilt, capture))
                if k is not None and k_last is not None and k > k_last:
                    step_dt = (k - k_last) * dt
                else:
                    step_dt = t - t_last if t_last is not None and t > t_last else dt
                out = stepper.step(t, step_dt, features, min(capture, t), pose, odom[-1][1:],
                                   tilt[-1][1])
                t_last, k_last = t, k
                rows.append([t, *map(float, out["command"]), float(out["mode"]),
                             float(out["status"]),
                             *(features if features is not None else (math.nan,) * 3),
                             float(out["si"]), float(log_time)])
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
        reader.close()
    if not rows:
        if skipped:
            missing = " and ".join(n for n, h in (("odom", odom), ("joint_states", tilt))
                                   if not h)
            raise ParameterError(f"--source: no {missing} before any of the {skipped} "
                                 f"detections on {wanted[source]}")
        raise ParameterError(f"--source: no {source} messages on {wanted[source]} "
                             f"(found: {', '.join(c for c in wanted if seen[c]) or 'none'})")
    table = np.array(rows)
    # Each step's recorded command: the first cmd_vel logged at its time or after, before the
    # next step.
    times = table[:, -1].astype(np.int64)
    logged = np.array(sorted(recorded), dtype=np.int64)
    answer = np.full((len(table), 2), np.nan)
    if logged.size:
        at = np.searchsorted(logged, times)
        nxt = np.append(times[1:], np.iinfo(np.int64).max)
        for i, j in enumerate(at):
            if j < logged.size and logged[j] < nxt[i]:
                answer[i] = recorded[int(logged[j])]
    commands = np.column_stack([table[:, :-1], answer])
    return Replay(commands, scenario, source, skipped)
