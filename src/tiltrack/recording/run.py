"""A run as the ROS 2 messages a robot would have sent, each stamped at its time.

The topics (`RUN_TOPICS`) are those of `tiltrack ros sim` and `tiltrack ros controller`, in
REP 103's frames (`tiltrack.geometry`): the odometry the controller used and the truth's, the
commands, the tilt joint, the box in whole pixels as a robot's detector sends it, the sub-pixel
features the controller was given stamped at their capture, the diagnostics and a 3-D view.
"""

import heapq
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from tiltrack.control.modes import MODE_NAMES
from tiltrack.control.settings import TILT_JOINT
from tiltrack.geometry import quaternion_from_yaw, ros_pose_from_paper
from tiltrack.params import Camera, Scenario
from tiltrack.recording.messages import build, message_class, stamp
from tiltrack.sensing import whole_pixel_box
from tiltrack.sim.layout import COL
from tiltrack.sim.result import SimulationResult

__all__ = ["FRAME_TOPICS", "MARKER_POINTS", "RUN_TOPICS", "SCENARIO_METADATA", "TRUTH_TOPICS",
           "FrameRecorder", "run_messages", "run_topics", "trace_messages", "write_recording"]

RUN_TOPICS: dict[str, str] = {
    "/odom": "nav_msgs/msg/Odometry",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/truth/odom": "nav_msgs/msg/Odometry",
    "/cmd_vel": "geometry_msgs/msg/Twist",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/target/roi": "sensor_msgs/msg/RegionOfInterest",
    "/target/features": "geometry_msgs/msg/PointStamped",
    "/target/errors": "geometry_msgs/msg/PointStamped",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/markers": "visualization_msgs/msg/MarkerArray",
}
"""A run's topics and their message types (frames add `FRAME_TOPICS`)."""

FRAME_TOPICS: dict[str, str] = {
    "/camera/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
    "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
    "/camera/detection": "visualization_msgs/msg/ImageMarker",
}
"""The camera's topics, where a run has frames: the frame, its intrinsics, and the box the
detector found in it as an overlay for an image panel (stamped as its frame)."""

SCENARIO_METADATA = "tiltrack"
"""The MCAP metadata record a run's recording carries its scenario in (key ``scenario``: TOML),
so that its replay steps the same controller."""

TRUTH_TOPICS = ("/truth/odom",)
"""The topics only a simulation has (a live run knows no truth)."""

JPEG_QUALITY = 90
"""The recorded frames' JPEG quality (OpenCV's 0-100)."""

MARKER_POINTS = 200
"""Points a path marker holds at most: each marker message thins the path so far to these, so
that the file grows linearly with the run, not with its square."""

MARKER_RATE_HZ = 2.0
"""How often the 3-D view is published [Hz of robot time]."""



def _header(t: float, frame: str) -> Any:
    return message_class("std_msgs/msg/Header")(stamp(t), frame)


def _odometry_messages(t: np.ndarray, z: np.ndarray, x: np.ndarray, theta: np.ndarray,
                       v: np.ndarray, w: np.ndarray) -> list[Any]:
    """A run's odometry messages, one a step: the frames' conversions over the whole run at
    once, then each message from its class (fields in order)."""
    x_r, y_r, yaw = ros_pose_from_paper(z, x, theta)
    q = quaternion_from_yaw(yaw)
    cls = {name: message_class(f"geometry_msgs/msg/{name}") for name in
           ("Point", "Quaternion", "Pose", "Vector3", "Twist", "PoseWithCovariance",
            "TwistWithCovariance")}
    odometry = message_class("nav_msgs/msg/Odometry")
    out = []
    for t_k, a, b, (qx, qy, qz, qw), v_k, w_k in zip(
            t.tolist(), np.asarray(x_r).tolist(), np.asarray(y_r).tolist(),
            np.asarray(q).tolist(), v.tolist(), w.tolist(), strict=True):
        pose = cls["Pose"](cls["Point"](a, b, 0.0), cls["Quaternion"](qx, qy, qz, qw))
        twist = cls["Twist"](cls["Vector3"](v_k, 0.0, 0.0), cls["Vector3"](0.0, 0.0, w_k))
        out.append(odometry(_header(t_k, "odom"), "base_link",
                            cls["PoseWithCovariance"](pose, _NO_COVARIANCE),
                            cls["TwistWithCovariance"](twist, _NO_COVARIANCE)))
    return out


_NO_COVARIANCE = np.zeros(36)  # (read only by the serialiser: one array for every message)


def _transform(odometry: Any) -> Any:
    """The odom -> base_link transform of an odometry message, as a robot's odometry node
    broadcasts it on /tf (a 3-D panel places the frames by it)."""
    pose = odometry.pose.pose
    p = pose.position
    stamped = message_class("geometry_msgs/msg/TransformStamped")(
        odometry.header, odometry.child_frame_id, message_class("geometry_msgs/msg/Transform")(
            message_class("geometry_msgs/msg/Vector3")(p.x, p.y, p.z), pose.orientation))
    return message_class("tf2_msgs/msg/TFMessage")([stamped])


def _diagnostics(t: float, row: np.ndarray, desired: np.ndarray) -> Any:
    pair = message_class("diagnostic_msgs/msg/KeyValue")  # (key, value)
    mode = int(row[COL["mode"]])
    errors = desired - row[COL["x_i"]:COL["d_x"] + 1]
    values = {"mode": MODE_NAMES[mode], "status": str(int(row[COL["status"]])),
              "si_px": f"{row[COL['si']]:.6g}", "det_b": f"{row[COL['det_b']]:.6g}",
              "x_i_px": f"{row[COL['x_i_meas']]:.6g}", "y_i_px": f"{row[COL['y_i_meas']]:.6g}",
              "d_x_px": f"{row[COL['d_x_meas']]:.6g}",
              "x_e_px": f"{errors[0]:.6g}", "y_e_px": f"{errors[1]:.6g}",
              "d_e_px": f"{errors[2]:.6g}", "noise_px": f"{row[COL['noise_px_est']]:.6g}"}
    # (level, name, message, hardware_id, values); (header, status)
    status = message_class("diagnostic_msgs/msg/DiagnosticStatus")(
        0, "tiltrack: tracking", MODE_NAMES[mode], "tiltrack",
        [pair(k, v) for k, v in values.items()])
    return message_class("diagnostic_msgs/msg/DiagnosticArray")(_header(t, ""), [status])


def _points(z: np.ndarray, x: np.ndarray, y: np.ndarray | float) -> list[Any]:
    """World points (the paper's z, x and height y) as `geometry_msgs/Point`s in REP 103."""
    x_r, y_r, _ = ros_pose_from_paper(np.asarray(z, float), np.asarray(x, float), 0.0)
    point = message_class("geometry_msgs/msg/Point")  # (x, y, z)
    return [point(a, b, c) for a, b, c in zip(np.atleast_1d(x_r).tolist(), np.atleast_1d(y_r).tolist(),
                               np.broadcast_to(np.asarray(y, float), np.shape(x_r)).tolist(),
                               strict=True)]


def _thinned(rows: np.ndarray) -> np.ndarray:
    """At most `MARKER_POINTS` of a path's rows, its first and last among them (evenly
    spaced in steps)."""
    if len(rows) <= MARKER_POINTS:
        return rows
    keep = np.unique(np.linspace(0, len(rows) - 1, MARKER_POINTS).round().astype(int))
    thinned: np.ndarray = rows[keep]
    return thinned


def _markers(t: float, trace: np.ndarray, k: int, truth: bool) -> Any:
    """The robot, the target and their paths up to step k, in the odom frame; without the
    truth (a live run), the robot where its odometry puts it, and no target."""
    header = _header(t, "odom")
    colours = {"robot": (0.1, 0.4, 0.9), "target": (0.9, 0.3, 0.1)}

    def colour(name: str) -> Any:
        r, g, b = colours[name]
        return build("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=1.0)

    def marker(name: str, ident: int, kind: int, position: Any, scale: float,
               points: list[Any] | None = None) -> Any:
        pose = build("geometry_msgs/msg/Pose", position=position,
                     orientation=build("geometry_msgs/msg/Quaternion", w=1.0))
        return build("visualization_msgs/msg/Marker", header=header, ns=name, id=ident,
                     type=kind, action=0, pose=pose, color=colour(name),
                     scale=build("geometry_msgs/msg/Vector3", x=scale, y=scale, z=scale),
                     points=points or [], frame_locked=False)

    path = _thinned(trace[:k + 1])
    where = ("robot_z", "robot_x") if truth else ("odom_z", "odom_x")
    origin = build("geometry_msgs/msg/Point")
    sphere, line = 2, 4  # visualization_msgs/Marker's SPHERE and LINE_STRIP
    # The path's last point is the step's own: the spheres stand on it.
    robot = _points(path[:, COL[where[0]]], path[:, COL[where[1]]], 0.0)
    markers = [marker("robot", 0, sphere, robot[-1], 0.2),
               marker("robot", 1, line, origin, 0.02, robot)]
    if truth:
        target = _points(path[:, COL["target_z"]], path[:, COL["target_x"]],
                         path[:, COL["target_y"]])
        markers[1:1] = [marker("target", 0, sphere, target[-1], 0.12)]
        markers.append(marker("target", 1, line, origin, 0.02, target))
    return build("visualization_msgs/msg/MarkerArray", markers=markers)


def _detection(t: float, box: list[int] | None) -> Any:
    """The detected box (x_offset, y_offset, width, height [px]) as an image panel's overlay,
    stamped as the frame it was found in; None (no detection) takes the last one away."""
    header = _header(t, "camera_optical")
    green = build("std_msgs/msg/ColorRGBA", g=1.0, a=1.0)
    polygon, add, remove = 3, 0, 1  # visualization_msgs/ImageMarker's POLYGON, ADD, REMOVE
    if box is None:
        return build("visualization_msgs/msg/ImageMarker", header=header, ns="detection",
                     type=polygon, action=remove)
    x0, y0, width, height = box
    corners = [(x0, y0), (x0 + width, y0), (x0 + width, y0 + height), (x0, y0 + height)]
    return build("visualization_msgs/msg/ImageMarker", header=header, ns="detection",
                 type=polygon, action=add, scale=2.0, outline_color=green,
                 points=[build("geometry_msgs/msg/Point", x=float(x), y=float(y))
                         for x, y in corners])


def run_topics(frames: bool, truth: bool = True) -> dict[str, str]:
    """A run's topics and their types: `RUN_TOPICS`, and `FRAME_TOPICS` with frames.

    Parameters
    ----------
    frames : bool
        Whether the run has camera frames.
    truth : bool
        Whether it knows the truth (a simulation); without it, no `TRUTH_TOPICS`.

    Returns
    -------
    dict
    """
    topics = RUN_TOPICS | (FRAME_TOPICS if frames else {})
    return {k: v for k, v in topics.items() if truth or k not in TRUTH_TOPICS}


class FrameRecorder:
    """A camera's sink (`tiltrack.vision.camera`) that keeps each frame as a JPEG, stamped.

    Parameters
    ----------
    camera : Camera
        The intrinsics its camera info gives.
    """

    def __init__(self, camera: Camera) -> None:
        self.camera = camera
        self.frames: list[tuple[float, bytes]] = []

    def __call__(self, info: Any) -> None:
        """Keep one frame (a `tiltrack.vision.camera.FrameInfo`)."""
        import cv2

        ok, jpeg = cv2.imencode(".jpg", info.frame, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if ok:
            self.frames.append((float(info.t), jpeg.tobytes()))

    def messages(self) -> Iterator[tuple[int, str, Any]]:
        """Each frame's compressed image and camera info, in time order."""
        cam = self.camera
        k = np.array([cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0])
        p = np.array([cam.fx, 0.0, cam.cx, 0.0, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0])
        for t, jpeg in self.frames:
            ns, header = round(t * 1e9), _header(t, "camera_optical")
            yield ns, "/camera/image_raw/compressed", build(
                "sensor_msgs/msg/CompressedImage", header=header, format="jpeg",
                data=np.frombuffer(jpeg, np.uint8))
            yield ns, "/camera/camera_info", build(
                "sensor_msgs/msg/CameraInfo", header=header, height=cam.image_height,
                width=cam.image_width, distortion_model="plumb_bob", d=np.zeros(5), k=k,
                r=np.eye(3).ravel(), p=p)


def run_messages(result: SimulationResult, frames: FrameRecorder | None = None
                 ) -> Iterator[tuple[int, str, Any]]:
    """A simulated run's messages in time order: (log time [ns], topic, message).

    Parameters
    ----------
    result : SimulationResult
        A run with a trace of every step (record stride 1).
    frames : FrameRecorder, optional
        Its camera's frames.

    Yields
    ------
    tuple
        Log time (the step's time, in nanoseconds), the topic (`run_topics`) and the message.
    """
    return trace_messages(result.scenario, result.trace, frames, truth=True)


def trace_messages(scenario: Scenario, trace: np.ndarray, frames: FrameRecorder | None = None,
                   truth: bool = True) -> Iterator[tuple[int, str, Any]]:
    """The messages of a loop's trace in time order: (log time [ns], topic, message).

    Parameters
    ----------
    scenario : Scenario
        The run's.
    trace : ndarray, shape (steps, columns)
        The loop's rows (`tiltrack.sim.layout.COL`), every step.
    frames : FrameRecorder, optional
        Its camera's frames: recorded with the detector's box on each.
    truth : bool
        Whether the trace's world is the truth (a simulation). A live run's is not: it gives
        no `TRUTH_TOPICS`, its errors are of the measured features, and its 3-D view shows
        the odometry.

    Yields
    ------
    tuple
        Log time (the step's time, in nanoseconds), the topic (`run_topics`) and the message.
    """
    steps = _step_messages(scenario, trace, truth,
                           None if frames is None else {round(t * 1e9) for t, _ in frames.frames})
    if frames is None:
        yield from steps
    else:
        yield from heapq.merge(steps, frames.messages(), key=lambda m: m[0])


def _step_messages(sc: Scenario, trace: np.ndarray, truth: bool, frame_stamps: set[int] | None
                   ) -> Iterator[tuple[int, str, Any]]:
    """The messages of each step of the trace (`RUN_TOPICS`; with `frame_stamps`, the
    detection drawn on each recorded frame)."""
    cam, sim = sc.camera, sc.simulation
    desired = np.asarray(sc.controller.desired, float)
    every = max(1, round(1.0 / (MARKER_RATE_HZ * sim.dt)))
    # The run at once where the math takes arrays; then one message at a time.
    t = trace[:, COL["t"]]
    v, w = trace[:, COL["v"]], trace[:, COL["w"]]
    odometry = _odometry_messages(t, trace[:, COL["odom_z"]], trace[:, COL["odom_x"]],
                                  trace[:, COL["odom_theta"]], v, w)
    true_odometry = _odometry_messages(t, trace[:, COL["robot_z"]], trace[:, COL["robot_x"]],
                                       trace[:, COL["robot_theta"]], v, w) if truth else []
    features = trace[:, COL["x_i_meas"]:COL["d_x_meas"] + 1]
    seen = np.all(np.isfinite(features), axis=1)
    boxes = np.zeros((len(trace), 4))
    if seen.any():
        boxes[seen] = whole_pixel_box(features[seen], cam.cx, cam.cy, cam.fx, cam.fy,
                                      cam.image_width, cam.image_height)
    # The image errors of eq. 6: of the true features, or without the truth of the measured.
    errors = desired - (trace[:, COL["x_i"]:COL["d_x"] + 1] if truth else features)
    captures = np.maximum(t - sc.sensing.latency_frames * sim.dt, 0.0)
    point, stamped = (message_class("geometry_msgs/msg/Point"),
                      message_class("geometry_msgs/msg/PointStamped"))
    vector, twist = (message_class("geometry_msgs/msg/Vector3"),
                     message_class("geometry_msgs/msg/Twist"))
    roi, joints = (message_class("sensor_msgs/msg/RegionOfInterest"),
                   message_class("sensor_msgs/msg/JointState"))
    rows = zip(t.tolist(), v.tolist(), w.tolist(), trace[:, COL["w_t"]].tolist(),
               trace[:, COL["tilt"]].tolist(), features.tolist(), boxes.astype(int).tolist(),
               errors.tolist(), captures.tolist(), strict=True)
    for k, (t_k, v_k, w_k, w_t, phi, f, box, e, capture) in enumerate(rows):
        ns = round(t_k * 1e9)
        yield ns, "/odom", odometry[k]
        yield ns, "/tf", _transform(odometry[k])
        if truth:
            yield ns, "/truth/odom", true_odometry[k]
        yield ns, "/joint_states", joints(_header(t_k, "base_link"), [TILT_JOINT],
                                          np.array([phi]), np.array([w_t]), _NO_EFFORT)
        # The features the controller was given, stamped at their frame's capture; NaN where
        # none came.
        yield ns, "/target/features", stamped(_header(capture, "camera_optical"), point(*f))
        # The box in whole pixels (x_offset, y_offset, height, width); empty where none came.
        yield ns, "/target/roi", roi(box[0], box[1], box[3], box[2], False)
        capture_ns = round(capture * 1e9)
        if frame_stamps is not None and capture_ns in frame_stamps:  # on the frame it came from
            yield ns, "/camera/detection", _detection(capture, box if seen[k] else None)
        # The image errors of eq. 6 at the step (x = x_e, y = y_e, z = d_e [px]): numbers a
        # plot reads.
        yield ns, "/target/errors", stamped(_header(t_k, "camera_optical"), point(*e))
        yield ns, "/cmd_vel", twist(vector(v_k, 0.0, 0.0), vector(0.0, 0.0, w_k))
        yield ns, "/diagnostics", _diagnostics(t_k, trace[k], desired)
        if k % every == 0 or k == len(trace) - 1:
            yield ns, "/markers", _markers(t_k, trace, k, truth)


_NO_EFFORT = np.zeros(0)


def write_recording(path: str | Path, scenario: Scenario, topics: Mapping[str, str],
                    messages: Iterable[tuple[int, str, Any]]) -> None:
    """Write a run's messages as an MCAP file, atomically, with its scenario as metadata
    (`SCENARIO_METADATA`, which `tiltrack.recording.replay.read_scenario` reads back).

    Parameters
    ----------
    path : str or Path
        The file; it appears complete or not at all (`tiltrack.io.write_file_atomically`).
    scenario : Scenario
        The run's.
    topics : mapping
        Topic to message type (`run_topics`).
    messages : iterable
        (log time [ns], topic, message), in time order (`run_messages`, `trace_messages`).
    """
    from tiltrack.io import write_file_atomically
    from tiltrack.recording.mcap_file import write_mcap
    from tiltrack.scenario import scenario_to_toml

    metadata = {SCENARIO_METADATA: {"scenario": scenario_to_toml(scenario)}}
    write_file_atomically(Path(path), lambda file: write_mcap(file, topics, messages, metadata))
