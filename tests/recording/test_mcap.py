"""`run --mcap`: the run as ROS 2 messages in an MCAP file, read back by a reader other than its
writer (mcap-ros2-support's own schema parser and CDR decoder; the writer serialises with
rosbags), topic by topic against the run's trace.csv."""

import csv
import dataclasses
import itertools
import math
import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.conftest import require_extra, with_simulation

require_extra("mcap")
require_extra("rosbags")
require_extra("mcap_ros2.decoder")

from tests.recording.support import decoded  # noqa: E402
from tiltrack.control.modes import MODE_NAMES  # noqa: E402
from tiltrack.recording.run import (  # noqa: E402
    FRAME_TOPICS,
    MARKER_POINTS,
    RUN_TOPICS,
    run_messages,
    run_topics,
)
from tiltrack.scenario import load_builtin, scenario_to_toml  # noqa: E402
from tiltrack.sensing import whole_pixel_box  # noqa: E402


def _read(path: Path) -> dict[str, list[tuple[int, str, Any]]]:
    """Each topic's (log time, schema name, message), by the independent reader."""
    out: dict[str, list[tuple[int, str, Any]]] = defaultdict(list)
    for topic, schema, log_time, msg in decoded(path):
        out[topic].append((log_time, schema, msg))
    return out


def _trace(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return {name: np.array([float(row[name]) for row in rows]) for name in rows[0]}


def _same(recorded: np.ndarray, written: np.ndarray) -> None:
    """The recording's full-precision values against trace.csv's 12 significant digits."""
    np.testing.assert_allclose(recorded, written, rtol=1e-11, atol=1e-13)


def _seconds(stamp: Any) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


@pytest.fixture(scope="module")
def noisy_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, np.ndarray]]:
    """`tiltrack run noisy --mcap` (30 s of it), as a user runs it."""
    folder = tmp_path_factory.mktemp("noisy")
    scenario = folder / "noisy.toml"
    scenario.write_text(scenario_to_toml(with_simulation(load_builtin("noisy"), duration=30.0)))
    done = subprocess.run([sys.executable, "-m", "tiltrack.cli", "run", str(scenario), "--out",
                           str(folder / "out"), "--mcap", str(folder / "run.mcap")],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return folder / "run.mcap", _trace(folder / "out" / "trace.csv")


def test_every_topic_has_its_type_a_message_a_step_and_rising_stamps(
        noisy_run: tuple[Path, dict[str, np.ndarray]]) -> None:
    path, trace = noisy_run
    read = _read(path)
    assert set(read) == set(RUN_TOPICS)
    n = len(trace["t"])
    assert n == 900
    for topic, messages in read.items():
        assert {schema for _, schema, _ in messages} == {RUN_TOPICS[topic]}, topic
        times = [t for t, _, _ in messages]
        assert all(b > a for a, b in itertools.pairwise(times)), topic
        if topic == "/markers":  # at 2 Hz of robot time, and the last step's
            assert len(messages) == math.ceil(n / 15) + (0 if (n - 1) % 15 == 0 else 1)
        else:
            assert len(messages) == n, topic
            np.testing.assert_array_equal(np.array(times), np.round(trace["t"] * 1e9))


def test_the_messages_hold_the_trace(noisy_run: tuple[Path, dict[str, np.ndarray]]) -> None:
    path, trace = noisy_run
    read = _read(path)
    scenario = load_builtin("noisy")
    cam, latency = scenario.camera, scenario.sensing.latency_frames
    assert latency > 0  # the features' stamps are their capture, before the step

    def column(topic: str, value: Any) -> np.ndarray:
        return np.array([value(m) for _, _, m in read[topic]], dtype=float)

    # REP 103: the paper's (z, x, theta) is (x, y, yaw) of the odom frame.
    for topic, prefix in (("/odom", "odom_"), ("/truth/odom", "robot_")):
        _same(column(topic, lambda m: m.pose.pose.position.x),
                                      trace[prefix + "z"])
        _same(column(topic, lambda m: m.pose.pose.position.y),
                                      trace[prefix + "x"])
        q = np.stack([column(topic, lambda m, a=a: getattr(m.pose.pose.orientation, a))
                      for a in "xyzw"], axis=1)
        yaw = 2.0 * np.arctan2(q[:, 2], q[:, 3])
        # (theta in trace.csv to 12 digits, and the quaternion's rounding: 1e-10 rad)
        np.testing.assert_allclose(np.angle(np.exp(1j * (yaw - trace[prefix + "theta"]))), 0.0,
                                   atol=1e-10)
        assert {m.header.frame_id for _, _, m in read[topic]} == {"odom"}
    # /tf: odom -> base_link where the odometry puts the robot, as its odometry node would say.
    for _, _, m in read["/tf"]:
        assert [(f.header.frame_id, f.child_frame_id) for f in m.transforms] == [
            ("odom", "base_link")]
    for axis, name in (("x", "z"), ("y", "x")):
        _same(column("/tf", lambda m, a=axis: getattr(m.transforms[0].transform.translation, a)),
              trace["odom_" + name])
    _same(column("/tf", lambda m: m.transforms[0].transform.rotation.z),
          column("/odom", lambda m: m.pose.pose.orientation.z))
    _same(column("/cmd_vel", lambda m: m.linear.x), trace["v"])
    _same(column("/cmd_vel", lambda m: m.angular.z), trace["w"])
    _same(column("/joint_states", lambda m: m.position[0]),
                                  trace["tilt"])
    _same(column("/joint_states", lambda m: m.velocity[0]),
                                  trace["w_t"])
    # The features the controller was given (NaN where none came), stamped at their capture.
    for axis, name in zip("xyz", ("x_i_meas", "y_i_meas", "d_x_meas"), strict=True):
        _same(column("/target/features", lambda m, a=axis: getattr(m.point, a)), trace[name])
    captures = column("/target/features", lambda m: _seconds(m.header.stamp))
    expected = np.maximum(trace["t"] - latency * scenario.simulation.dt, 0.0)
    np.testing.assert_allclose(captures, expected, atol=1e-9)
    # The box in whole pixels, as a robot's detector sends it; empty where nothing came.
    features = np.stack([trace["x_i_meas"], trace["y_i_meas"], trace["d_x_meas"]], axis=1)
    seen = np.all(np.isfinite(features), axis=1)
    assert 0 < seen.sum() < len(seen)  # noisy drops some
    boxes = np.array([[m.x_offset, m.y_offset, m.width, m.height]
                      for _, _, m in read["/target/roi"]], dtype=float)
    np.testing.assert_array_equal(boxes[~seen], 0.0)
    np.testing.assert_array_equal(boxes[seen], whole_pixel_box(
        features[seen], cam.cx, cam.cy, cam.fx, cam.fy, cam.image_width, cam.image_height))
    # The image errors of eq. 6, of the true features (trace.csv's features, to 12 digits of
    # up to a hundred pixels, less the set point: to 1e-9 px).
    desired = np.asarray(scenario.controller.desired)
    for axis, name, index in zip("xyz", ("x_i", "y_i", "d_x"), range(3), strict=True):
        np.testing.assert_allclose(
            column("/target/errors", lambda m, a=axis: getattr(m.point, a)),
            desired[index] - trace[name], rtol=0, atol=1e-9)
    # The diagnostics: the mode and the SI of each step.
    values = [{kv.key: kv.value for kv in m.status[0].values} for _, _, m in read["/diagnostics"]]
    assert [v["mode"] for v in values] == [MODE_NAMES[int(k)] for k in trace["mode"]]
    np.testing.assert_allclose([float(v["si_px"]) for v in values], trace["si"], rtol=1e-5)


def test_the_3d_view_is_the_paths_so_far_thinned(
        noisy_run: tuple[Path, dict[str, np.ndarray]]) -> None:
    path, trace = noisy_run
    markers = _read(path)["/markers"]
    last = {(m.ns, m.id): m for m in markers[-1][2].markers}
    robot_path, target_path = last[("robot", 1)].points, last[("target", 1)].points
    assert len(robot_path) == len(target_path) == MARKER_POINTS  # thinned from 900 steps
    _same(np.array([robot_path[-1].x, robot_path[-1].y]),
          np.array([trace["robot_z"][-1], trace["robot_x"][-1]]))
    _same(np.array([target_path[0].x, target_path[0].y, target_path[0].z]),
          np.array([trace["target_z"][0], trace["target_x"][0], trace["target_y"][0]]))
    assert last[("robot", 0)].pose.position == robot_path[-1]  # the sphere on the path's end


def test_a_recording_grows_linearly_with_the_run(tmp_path: Path) -> None:
    from tiltrack.recording.mcap_file import write_mcap
    from tiltrack.sim import simulate

    sizes = []
    for seconds in (40.0, 80.0, 160.0):
        result = simulate(with_simulation(load_builtin("noisy"), duration=seconds))
        write_mcap(tmp_path / f"{seconds:g}.mcap", RUN_TOPICS, run_messages(result))
        sizes.append((tmp_path / f"{seconds:g}.mcap").stat().st_size)
    # Each doubling of the run about doubles the file (measured 2.16 and 2.22: a longer path's
    # thinned points compress a little less), where paths kept whole give 2.57 and 3.56.
    assert 1.8 < sizes[1] / sizes[0] < 2.45 and 1.8 < sizes[2] / sizes[1] < 2.45, sizes


def test_frames_are_recorded_as_jpeg_with_their_camera_info(tmp_path: Path) -> None:
    cv2 = require_extra("cv2")
    from tiltrack.recording.mcap_file import write_mcap
    from tiltrack.recording.run import FrameRecorder
    from tiltrack.sim.loop import run_loop
    from tiltrack.sim.result import SimulationResult
    from tiltrack.vision.camera import rendered_camera

    scenario = with_simulation(load_builtin("static"), duration=2.0)
    scenario = dataclasses.replace(scenario, vision=dataclasses.replace(scenario.vision,
                                                                        detector="blob"))
    frames = FrameRecorder(scenario.camera)
    traces, _ = run_loop([scenario], 1, {0: rendered_camera(scenario, 0, frames)})
    result = SimulationResult(scenario, traces[0])
    path = tmp_path / "frames.mcap"
    write_mcap(path, run_topics(True), run_messages(result, frames))
    read = _read(path)
    assert set(read) == set(RUN_TOPICS) | set(FRAME_TOPICS)
    images, infos = read["/camera/image_raw/compressed"], read["/camera/camera_info"]
    assert len(images) == len(infos) == len(result.trace) == 60
    cam = scenario.camera
    for (t, _, image), (t_info, _, info), row_t in zip(images, infos, result["t"], strict=True):
        assert t == t_info == round(row_t * 1e9) and image.format == "jpeg"
        assert (info.width, info.height) == (cam.image_width, cam.image_height)
        assert list(info.k) == [cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0]
    picture = cv2.imdecode(np.frombuffer(bytes(images[30][2].data), np.uint8), cv2.IMREAD_COLOR)
    assert picture.shape == (cam.image_height, cam.image_width, 3)
    # The frame the detector saw: the ball found in the decoded JPEG where it projects.
    from tiltrack.vision.detect import features_from_detection, make_detector

    found = make_detector("blob", cam, scenario.vision).detect(picture)
    assert found is not None
    np.testing.assert_allclose(features_from_detection(found, cam.cx, cam.cy),
                               result.features[30], atol=1.0)
    # On each frame, the box the detector found in it (the whole-pixel box of /target/roi), as
    # an image panel's overlay stamped as the frame.
    overlays, boxes = read["/camera/detection"], read["/target/roi"]
    assert len(overlays) == len(images)
    for (_, _, image), (_, _, overlay), (_, _, roi) in zip(images, overlays, boxes, strict=True):
        assert _seconds(overlay.header.stamp) == _seconds(image.header.stamp)
        assert overlay.action == 0  # ADD
        corners = [(p.x, p.y) for p in overlay.points]
        x0, y0, x1, y1 = roi.x_offset, roi.y_offset, roi.x_offset + roi.width, \
            roi.y_offset + roi.height
        assert corners == [(x0, y0), (x1, y0), (x1, y1), (x0, y1)] and roi.width > 0
    # Frame 30's overlay outlines the ball the detector finds in the decoded JPEG.
    corners = np.array([(p.x, p.y) for p in overlays[30][2].points])
    x, y, w, h = found.box
    np.testing.assert_allclose(corners[[0, 2]], [(x, y), (x + w, y + h)], atol=2.0)


LAYOUT = Path(__file__).resolve().parents[2] / "docs" / "foxglove" / "tiltrack-layout.json"


def _layout_topics(node: object) -> set[str]:
    """The topics a Foxglove layout names: in its message paths ('/cmd_vel.linear.x'), its
    image topics and its 3-D panel's topic settings."""
    found: set[str] = set()
    if isinstance(node, dict):
        for key, value in node.items():
            if isinstance(key, str) and key.startswith("/"):
                found.add(key)
            found |= _layout_topics(value)
    elif isinstance(node, list):
        for value in node:
            found |= _layout_topics(value)
    elif isinstance(node, str) and node.startswith("/"):
        found.add(re.split(r"[.\[{]", node, maxsplit=1)[0])
    return found


def test_the_foxglove_layout_names_only_topics_a_run_records(tmp_path: Path) -> None:
    import json

    layout = json.loads(LAYOUT.read_text())
    panels = set(layout["configById"])
    assert {p.split("!")[0] for p in panels} == {"Image", "Plot", "3D", "StateTransitions"}

    def leaves(node: object) -> set[str]:
        return {node} if isinstance(node, str) else leaves(node["first"]) | leaves(
            node["second"])  # type: ignore[index]

    assert leaves(layout["layout"]) == panels  # every panel placed, none missing
    named = _layout_topics(layout["configById"])
    assert {"/camera/image_raw/compressed", "/camera/detection", "/target/errors", "/cmd_vel",
            "/markers", "/diagnostics"} <= named
    assert named <= set(run_topics(True)), named - set(run_topics(True))


def test_a_bad_mcap_path_is_refused_in_one_line_before_the_run(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, "-m", "tiltrack.cli", "run", "noisy", "--out",
                           str(tmp_path / "out"), "--mcap", str(tmp_path / "no" / "run.mcap")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0 and "--mcap: no folder for" in done.stderr
    assert not (tmp_path / "out").exists()


def test_a_frame_without_a_detection_takes_the_overlay_away() -> None:
    from tiltrack.recording.run import FrameRecorder, trace_messages
    from tiltrack.sim import simulate
    from tiltrack.sim.layout import COL

    result = simulate(with_simulation(load_builtin("static"), duration=1.0))
    trace = result.trace.copy()
    trace[10:20, COL["x_i_meas"]:COL["d_x_meas"] + 1] = np.nan  # no detection in these
    frames = FrameRecorder(result.scenario.camera)
    frames.frames = [(t, b"") for t in trace[:, COL["t"]][::2].tolist()]  # every other step
    overlays = [m for _, topic, m in trace_messages(result.scenario, trace, frames)
                if topic == "/camera/detection"]
    assert len(overlays) == len(frames.frames)  # one a frame, none for a step without one
    seen = [m.action == 0 and len(m.points) == 4 for m in overlays]
    assert seen == [not 10 <= k < 20 for k in range(0, len(trace), 2)]
    assert all(m.action == 1 for m, ok in zip(overlays, seen, strict=True) if not ok)  # REMOVE
