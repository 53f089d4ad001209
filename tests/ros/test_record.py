"""`ros controller --record FILE`: what the node received and sent, as MCAP, read back by a
reader other than the writer (mcap-ros2-support's decoder; the node serialises with rclpy)."""

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from tests.conftest import require_extra
from tests.recording.support import decoded
from tests.ros.test_nodes import TRACE_COLUMNS, run_pair

require_extra("rclpy")
require_extra("mcap")
require_extra("mcap_ros2.decoder")


def test_the_controller_records_what_it_received_and_sent(tmp_path: Path) -> None:
    from tiltrack.recording.run import RUN_TOPICS

    record, world = tmp_path / "node.mcap", tmp_path / "world.mcap"
    trace = run_pair(tmp_path, ["--lockstep", "--mcap", str(world)], 3.0, 120,
                     controller_args=("--record", str(record)))
    # The simulator's own recording (`ros sim --mcap`): the run, topic by topic, as `run`'s.
    counts: dict[str, int] = defaultdict(int)
    for topic, schema, _, _ in decoded(world):
        assert schema == RUN_TOPICS[topic]
        counts[topic] += 1
    assert set(counts) == set(RUN_TOPICS)
    assert all(n == len(trace) for topic, n in counts.items() if topic != "/markers")
    assert record.exists() and not list(tmp_path.glob(".node.mcap.tmp-*"))
    read: dict[str, list[tuple[int, str, Any]]] = defaultdict(list)
    for topic, schema, log_time, msg in decoded(record):
        read[topic].append((log_time, schema, msg))
    types = {topic: {schema for _, schema, _ in messages} for topic, messages in read.items()}
    # (No camera info: the simulator sends one with its frames, and this run has none.)
    assert types == {
        "/odom": {"nav_msgs/msg/Odometry"}, "/joint_states": {"sensor_msgs/msg/JointState"},
        "/target/box": {"geometry_msgs/msg/PolygonStamped"},
        "/cmd_vel": {"geometry_msgs/msg/Twist"}, "/tilt/velocity": {"std_msgs/msg/Float64"},
        "/diagnostics": {"diagnostic_msgs/msg/DiagnosticArray"}}
    steps = len(trace)
    assert len(read["/target/box"]) == steps and len(read["/odom"]) >= steps
    for messages in read.values():
        times = [t for t, _, _ in messages]
        assert times == sorted(times)
    # Each step's commands, as the step's diagnostics give them to the last bit, were sent.
    answers = []
    for _, _, msg in read["/diagnostics"]:
        values = {s.name.rsplit(": ", 1)[-1]: {kv.key: kv.value for kv in s.values}
                  for s in msg.status}
        if "v" in values["tracking"]:
            answers.append([float(values["tracking"][k]) for k in ("v", "w", "w_t")])
    assert len(answers) == steps
    sent = np.array([[m.linear.x, m.angular.z] for _, _, m in read["/cmd_vel"]])
    tilt = np.array([m.data for _, _, m in read["/tilt/velocity"]])
    moving = np.array(answers)
    assert {tuple(row) for row in moving[:, :2]} <= {tuple(row) for row in sent}
    assert set(moving[:, 2]) <= set(tilt)
    # And the simulator applied them: its trace's commands are the recorded ones (trace.csv's
    # to its 12 digits).
    v = trace[:, TRACE_COLUMNS.index("v")]
    np.testing.assert_allclose(np.sort(v[v != 0.0]), np.sort(moving[:, 0][moving[:, 0] != 0]),
                               rtol=1e-11)
