"""`live --source RECORDING`: a recording's detections through the controller, in recorded time,
with the odometry and the tilt at each capture. A run's recording replayed gives the run's
commands again; a bag written by rosbags' own writer (not the project's) is read the same way;
a bad recording is refused in one line."""

import csv
import dataclasses
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.conftest import require_extra, with_simulation

require_extra("mcap")
require_extra("rosbags")

from tiltrack.recording.replay import REPLAY_COLUMNS, is_recording  # noqa: E402
from tiltrack.scenario import load_builtin, scenario_to_toml  # noqa: E402


def _tiltrack(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "tiltrack.cli", *args], capture_output=True,
                          text=True, timeout=600)


def _csv(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return {name: np.array([float(row[name]) for row in rows]) for name in rows[0]}


def _recorded(folder: Path, whole_pixel: bool) -> tuple[Path, dict[str, np.ndarray]]:
    """`tiltrack run` of 30 s of `noisy` with --mcap: the recording and the run's trace."""
    scenario = with_simulation(load_builtin("noisy"), duration=30.0)
    text = scenario_to_toml(scenario)
    if whole_pixel:
        text, count = re.subn(r"whole_pixel_box = false", "whole_pixel_box = true", text)
        assert count == 1
    (folder / "run.toml").write_text(text)
    done = _tiltrack("run", str(folder / "run.toml"), "--out", str(folder / "run"), "--mcap",
                     str(folder / "run.mcap"))
    assert done.returncode == 0, done.stderr
    return folder / "run.mcap", _csv(folder / "run" / "trace.csv")


@pytest.fixture(scope="module")
def sub_pixel(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, np.ndarray]]:
    return _recorded(tmp_path_factory.mktemp("sub_pixel"), whole_pixel=False)


def _replayed(tmp_path: Path, recording: Path, *options: str) -> dict[str, np.ndarray]:
    done = _tiltrack("live", "--source", str(recording), *options, "--out",
                     str(tmp_path / "replay"))
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("replay: 900 steps"), done.stdout
    commands = _csv(tmp_path / "replay" / "commands.csv")
    assert tuple(commands) == REPLAY_COLUMNS
    return commands


def test_a_runs_features_replayed_give_its_commands_again(
        sub_pixel: tuple[Path, dict[str, np.ndarray]], tmp_path: Path) -> None:
    # The features, their capture stamps and the odometry and tilt the controller saw are
    # recorded; the same controller (the scenario the recording carries) answers the same.
    recording, trace = sub_pixel
    replay = _replayed(tmp_path, recording, "--features-topic", "/target/features")
    for name in ("v", "w", "w_t"):
        np.testing.assert_allclose(replay[name], trace[name], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(replay["mode"], trace["mode"])
    np.testing.assert_allclose(replay["x_i_meas"], trace["x_i_meas"], rtol=1e-11)
    # And the recorded cmd_vel is set beside each step's command: the same, to the last bits.
    assert np.max(np.abs(replay["v"] - replay["recorded_v"])) < 1e-12


def test_boxes_carry_whole_pixels_and_replay_a_whole_pixel_run(
        sub_pixel: tuple[Path, dict[str, np.ndarray]], tmp_path: Path) -> None:
    # Whole-pixel boxes cannot carry noisy's sub-pixel features: replayed, they give other
    # commands; a run that measures whole pixels itself gets its commands again from them.
    recording, trace = sub_pixel
    coarse = _replayed(tmp_path / "sub", recording, "--box-topic", "/target/roi")
    assert np.max(np.abs(coarse["v"] - trace["v"])) > 1e-3
    whole, whole_trace = _recorded(tmp_path, whole_pixel=True)
    boxes = _replayed(tmp_path / "whole", whole, "--box-topic", "/target/roi")
    for name in ("v", "w", "w_t"):
        np.testing.assert_allclose(boxes[name], whole_trace[name], rtol=0, atol=1e-9)


LAG = 0.01  # the detections logged after their step's odometry, as a detector's come


class ElsewhereBag:
    """A robot's bag as rosbags' own writer and type store make it, not the project's writer:
    a run's odometry at 50 Hz and a two-joint state at 100 Hz on topics of other names,
    stamped apart from the 30 Hz detections."""

    def __init__(self, trace: np.ndarray) -> None:
        from rosbags.typesys import Stores, get_typestore

        from tiltrack.sim.layout import COL

        self.store = get_typestore(Stores.ROS2_HUMBLE)
        self.T, self.trace, self.col = self.store.types, trace, COL
        self.t = trace[:, COL["t"]]
        self.messages: list[tuple[int, str, str, object]] = []
        for t in np.arange(0.0, self.t[-1] + 1e-9, 0.02):  # odometry at 50 Hz
            self.add(t, "/robot/odom", "nav_msgs/msg/Odometry", self.odometry(t))
        for t in np.arange(0.005, self.t[-1] + 1e-9, 0.01):  # the tilt at 100 Hz, off the grid
            self.add(t, "/robot/joint_states", "sensor_msgs/msg/JointState", self.T[
                "sensor_msgs/msg/JointState"](header=self.header(t, "base_link"),
                                              name=["pan_joint", "tilt_joint"],
                                              position=np.array([0.0, self.at(t, "tilt")]),
                                              velocity=np.zeros(2), effort=np.zeros(0)))

    def header(self, t: float, frame: str) -> object:
        ns = round(t * 1e9)
        return self.T["std_msgs/msg/Header"](stamp=self.T["builtin_interfaces/msg/Time"](
            sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)

    def at(self, t: float, name: str) -> float:  # the run's signal between its steps
        return float(np.interp(t, self.t, self.trace[:, self.col[name]]))

    def odometry(self, t: float) -> object:
        T, yaw = self.T, self.at(t, "odom_theta")
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=self.at(t, "odom_z"), y=self.at(t, "odom_x"),
                                                  z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=np.sin(yaw / 2),
                                                          w=np.cos(yaw / 2)))
        zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        return T["nav_msgs/msg/Odometry"](
            header=self.header(t, "odom"), child_frame_id="base_link",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
                covariance=np.zeros(36)))

    def add(self, t: float, topic: str, kind: str, message: object) -> None:
        self.messages.append((round(t * 1e9), topic, kind, message))

    def write(self, folder: Path) -> list[Path]:
        """The bag as a rosbag2 folder of each storage: sqlite3 and MCAP."""
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.messages.sort(key=lambda m: m[0])
        kinds = {topic: kind for _, topic, kind, _ in self.messages}
        bags = []
        for plugin in (StoragePlugin.SQLITE3, StoragePlugin.MCAP):
            bag = folder / f"bag_{plugin.name.lower()}"
            with Writer(bag, version=8, storage_plugin=plugin) as writer:
                connections = {topic: writer.add_connection(topic, kind, typestore=self.store)
                               for topic, kind in kinds.items()}
                for log_time, topic, kind, message in self.messages:
                    writer.write(connections[topic], log_time,
                                 self.store.serialize_cdr(message, kind))
            assert is_recording(bag)
            bags.append(bag)
        return bags


ROBOT_TOPICS = ("--topic", "odom=/robot/odom", "--topic", "joint_states=/robot/joint_states")


def test_a_bag_written_elsewhere_is_replayed_at_its_own_rates(tmp_path: Path) -> None:
    # The features the run's controller was given, in a bag written elsewhere. Replayed, the
    # controller gets the run's odometry and tilt at each capture to within the interpolation
    # between the samples, and answers as the run did.
    from tiltrack.sim import simulate
    from tiltrack.sim.layout import COL

    scenario = with_simulation(load_builtin("noisy"), duration=20.0)
    trace = simulate(scenario).trace
    latency = scenario.sensing.latency_frames * scenario.simulation.dt
    bag = ElsewhereBag(trace)
    T = bag.T
    for k, t in enumerate(bag.t):
        f = trace[k, COL["x_i_meas"]:COL["d_x_meas"] + 1]
        bag.add(t + LAG, "/target/features", "geometry_msgs/msg/PointStamped",
                T["geometry_msgs/msg/PointStamped"](
                    header=bag.header(max(0.0, t - latency), "camera_optical"),
                    point=T["geometry_msgs/msg/Point"](x=f[0], y=f[1], z=f[2])))
    (tmp_path / "noisy.toml").write_text(scenario_to_toml(scenario))
    for path in bag.write(tmp_path):
        done = _tiltrack("live", "--source", str(path), "--features-topic", "/target/features",
                         *ROBOT_TOPICS, "--scenario", str(tmp_path / "noisy.toml"), "--out",
                         str(tmp_path / f"{path.name}_out"))
        assert done.returncode == 0, done.stderr
        replay = _csv(tmp_path / f"{path.name}_out" / "commands.csv")
        np.testing.assert_allclose(replay["t"], bag.t + LAG, atol=1e-9)
        # The odometry and the tilt come between their samples (linear over 20 and 10 ms): the
        # modes are the run's, the commands within a hundredth of theirs. Measured: at most
        # 0.0059 m/s, 0.0008 and 0.0029 rad/s (of up to 0.71 m/s, 0.15 and 0.16 rad/s), 0.0006
        # m/s and 0.0003 rad/s RMS: the replay steps 10 ms after the run, its prediction 10 ms
        # longer and its newest odometry up to 20 ms old.
        np.testing.assert_array_equal(replay["mode"], trace[:, COL["mode"]])
        for column, worst, rms in (("v", 0.01, 1e-3), ("w", 0.002, 5e-4),
                                   ("w_t", 0.005, 5e-4)):
            error = np.abs(replay[column] - trace[:, COL[column]])
            assert np.max(error) < worst and np.sqrt(np.mean(error**2)) < rms, (path, column)
        assert np.all(np.isnan(replay["recorded_v"]))  # no cmd_vel in this bag


def test_a_bags_rendered_video_is_tracked_as_the_run_through_pixels(tmp_path: Path) -> None:
    # A rendered video (raw bgr8 frames, stamped at their capture) in a bag written elsewhere,
    # with the odometry and the tilt at their own rates: replayed through the blob detector, it
    # is tracked as the same scenario's `run --vision blob` tracks it.
    require_extra("cv2")
    from tiltrack.sim.layout import COL
    from tiltrack.sim.loop import run_loop
    from tiltrack.vision.camera import rendered_camera

    base = with_simulation(load_builtin("static"), duration=6.0)
    scenario = dataclasses.replace(base, vision=dataclasses.replace(base.vision,
                                                                    detector="blob"))
    frames: list[tuple[float, np.ndarray]] = []
    traces, _ = run_loop([scenario], 1, {0: rendered_camera(
        scenario, 0, lambda info: frames.append((info.t, info.frame.copy())))})
    trace = traces[0]
    bag = ElsewhereBag(trace)
    for t, frame in frames:
        bag.add(t + LAG, "/robot/camera/image_raw", "sensor_msgs/msg/Image",
                bag.T["sensor_msgs/msg/Image"](
                    header=bag.header(t, "camera_optical"), height=frame.shape[0],
                    width=frame.shape[1], encoding="bgr8", is_bigendian=0,
                    step=frame.shape[1] * 3, data=frame.reshape(-1)))
    (tmp_path / "static.toml").write_text(scenario_to_toml(scenario))
    for path in bag.write(tmp_path):
        done = _tiltrack("live", "--source", str(path), "--detector", "blob", *ROBOT_TOPICS,
                         "--topic", "image=/robot/camera/image_raw", "--scenario",
                         str(tmp_path / "static.toml"), "--out", str(tmp_path / f"{path.name}_out"))
        assert done.returncode == 0, done.stderr
        replay = _csv(tmp_path / f"{path.name}_out" / "commands.csv")
        assert len(replay["t"]) == len(frames) == len(trace)
        # The same frames through the same detector: the features the run measured.
        found = np.isfinite(replay["x_i_meas"])
        np.testing.assert_array_equal(found, np.isfinite(trace[:, COL["x_i_meas"]]))
        np.testing.assert_allclose(replay["x_i_meas"][found], trace[found, COL["x_i_meas"]],
                                   atol=1e-9)
        # Its commands, as the bag above: measured at most 0.0043 m/s, 0.0045 and 0.0013 rad/s
        # (of up to 0.58 m/s, 0.11 and 0.08 rad/s, in the first steps), 0.0009 m/s, 0.0005 and
        # 0.00015 rad/s RMS.
        np.testing.assert_array_equal(replay["mode"], trace[:, COL["mode"]])
        for column, worst, rms in (("v", 0.01, 2e-3), ("w", 0.01, 1e-3), ("w_t", 0.005, 5e-4)):
            error = np.abs(replay[column] - trace[:, COL[column]])
            assert np.max(error) < worst and np.sqrt(np.mean(error**2)) < rms, (path, column)


@pytest.mark.parametrize(("make", "options", "says"), [
    (lambda good, path: path.write_bytes(good.read_bytes()[:50_000]),
     ("--features-topic", "/target/features"), "--source: not a readable recording"),
    (lambda good, path: path.write_bytes(b"not an mcap file"),
     ("--features-topic", "/target/features"), "--source: not a readable recording"),
    (lambda good, path: path.write_bytes(good.read_bytes()),
     ("--features-topic", "/cmd_vel"),
     "--features-topic /cmd_vel: a geometry_msgs/msg/Twist, expected geometry_msgs/msg/PointStamped"),
    (lambda good, path: path.write_bytes(good.read_bytes()),
     ("--box-topic", "/camera/image_raw"), "--source: no box messages on /camera/image_raw"),
    (lambda good, path: path.write_bytes(good.read_bytes()),
     ("--features-topic", "/target/features", "--topic", "odom=/none"),
     "--source: no odom before any of the 900 detections on /target/features"),
    (lambda good, path: path.write_bytes(good.read_bytes()), (),
     "--source RECORDING: give --detector (its images), --features-topic or --box-topic"),
    (lambda good, path: path.write_bytes(good.read_bytes()), ("--detector", "blob"),
     "--source: no image messages on /camera/image_raw/compressed"),
    (lambda good, path: None, ("--features-topic", "/target/features"),
     "--source: no such file or folder"),
])
def test_a_bad_recording_is_refused_in_one_line_and_nothing_is_written(
        sub_pixel: tuple[Path, dict[str, np.ndarray]], tmp_path: Path, make: object,
        options: tuple[str, ...], says: str) -> None:
    bad = tmp_path / "bad.mcap"
    make(sub_pixel[0], bad)  # type: ignore[operator]
    done = _tiltrack("live", "--source", str(bad), *options, "--out", str(tmp_path / "out"))
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and says in done.stderr, done.stderr
    assert not (tmp_path / "out").exists()


def test_what_names_a_recording(tmp_path: Path) -> None:
    (tmp_path / "folder").mkdir()
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    assert is_recording("run.mcap") and is_recording("bag_0.db3")
    assert is_recording(tmp_path / "bag") and not is_recording(tmp_path / "folder")
    assert not is_recording("clip.mp4") and not is_recording("0")


def test_a_live_run_records_what_it_saw_and_its_recording_replays_its_commands(
        tmp_path: Path) -> None:
    # `live --mcap`: a video's frames, the detector's box on each and the commands, with no
    # truth to record (no /truth/odom). Its stamped features replayed give live's commands.
    require_extra("cv2")
    require_extra("mcap_ros2.decoder")
    from tests.recording.support import decoded
    from tiltrack.recording.run import run_topics

    scenario = with_simulation(load_builtin("static"), duration=4.0)
    (tmp_path / "static.toml").write_text(scenario_to_toml(scenario))
    done = _tiltrack("run", str(tmp_path / "static.toml"), "--vision", "blob", "--out",
                     str(tmp_path / "run"), "--video", str(tmp_path / "view.avi"), "--raw")
    assert done.returncode == 0, done.stderr
    done = _tiltrack("live", "--source", str(tmp_path / "view.avi"), "--detector", "blob",
                     "--scenario", str(tmp_path / "static.toml"), "--out", str(tmp_path / "live"),
                     "--mcap", str(tmp_path / "live.mcap"), "--quiet")
    assert done.returncode == 0, done.stderr
    live = _csv(tmp_path / "live" / "commands.csv")
    frames = len(live["t"])
    assert frames == 120
    read: dict[str, list[Any]] = {}
    for topic, schema, _, message in decoded(tmp_path / "live.mcap"):
        assert schema == run_topics(True, truth=False)[topic]
        read.setdefault(topic, []).append(message)
    assert set(read) == set(run_topics(True, truth=False)) and "/truth/odom" not in read
    assert {topic: len(m) for topic, m in read.items() if topic != "/markers"} == dict.fromkeys(
        set(read) - {"/markers"}, frames)
    sent = np.array([[m.linear.x, m.angular.z] for m in read["/cmd_vel"]])
    np.testing.assert_allclose(sent, np.stack([live["v"], live["w"]], axis=1), rtol=1e-9,
                               atol=1e-12)  # commands.csv's 10 digits
    found = np.array([[p.x, p.y, p.z] for p in (m.point for m in read["/target/features"])])
    np.testing.assert_allclose(found, np.stack([live["x_i_meas"], live["y_i_meas"],
                                                live["d_x_meas"]], axis=1), rtol=1e-9)
    assert all(len(m.points) == 4 for m in read["/camera/detection"])  # the ball on each frame
    # The 3-D view shows the robot where its odometry puts it, and no target it cannot know.
    assert {m.ns for m in read["/markers"][-1].markers} == {"robot"}
    done = _tiltrack("live", "--source", str(tmp_path / "live.mcap"), "--features-topic",
                     "/target/features", "--out", str(tmp_path / "replay"))
    assert done.returncode == 0, done.stderr
    replay = _csv(tmp_path / "replay" / "commands.csv")
    for name in ("v", "w", "w_t"):  # measured 5e-11: commands.csv's digits
        np.testing.assert_allclose(replay[name], live[name], rtol=0, atol=1e-9)


def test_frames_decoded_ahead_keep_the_recordings_order() -> None:
    # The replay decodes up to _AHEAD frames ahead on a pool; the messages reach the step in
    # their log order all the same, each image with its own frame.
    from concurrent.futures import ThreadPoolExecutor

    from tiltrack.recording import replay as module

    roles = ["odom", "image", "joint_states", "image", "image", "cmd_vel"] * 7 + ["image"]
    messages = [(k, role, f"{role}{k}") for k, role in enumerate(roles)]
    with ThreadPoolExecutor(2) as pool:
        out = list(module._decoding_ahead(iter(messages), pool, lambda msg: msg.upper()))
    assert [(k, role) for k, role, _ in out] == [(k, role) for k, role, _ in messages]
    for (_, role, msg), (_, _, got) in zip(messages, out, strict=True):
        if role == "image":
            assert got[0] == msg and got[1].result() == msg.upper()
        else:
            assert got == msg
