"""Ten minutes of robot time with both nodes in lock step (`tiltrack ros soak`): memory that
does not grow, no step missed, a latency that does not creep (`make ros-soak` runs the hour)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import require_extra
from tests.ros.support import fresh_domain, ros_env

require_extra("rclpy")


def test_latency_windows_by_hand() -> None:
    from tiltrack.ros.soak import latency_windows

    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    ms = np.array([1.0, 3.0, np.nan, 5.0, 7.0, 9.0])
    cpu = np.array([0.5, np.nan, 0.25, 0.75, 1.0, 2.0])
    windows = latency_windows(t, ms, 3.0, cpu)
    assert [(w["start_s"], w["steps"], w["median_ms"], w["cpu_median_ms"]) for w in windows] \
        == [(0.0, 2, 2.0, 0.5), (3.0, 3, 7.0, 1.0)]
    assert windows[1]["p99_ms"] == pytest.approx(7.0 + 0.98 * 2.0)  # linear, at 0.99 x 2


@pytest.mark.long
def test_ten_minutes_in_lock_step_hold_memory_steps_and_latency(tmp_path: Path) -> None:
    out = tmp_path / "soak"
    done = subprocess.run([sys.executable, "-m", "tiltrack.cli", "ros", "soak", "--duration",
                           "600", "--window", "120", "--out", str(out)],
                          env=ros_env(fresh_domain()), capture_output=True, text=True,
                          timeout=900)
    assert done.returncode == 0, done.stdout + done.stderr
    report = json.loads((out / "soak.json").read_text())
    assert report["steps"] == 18_000 and report["steps_answered"] == 18_000
    assert report["missed_answers"] == 0 and report["extrapolated_steps"] == 0
    growth = report["memory_growth_after_first_sample_mb"]
    assert growth["simulator_mb"] < 5.0 and growth["controller_mb"] < 5.0, report["memory_mb"]
    assert len(report["memory_mb"]) >= 10  # one sample a minute
    windows = report["latency_windows"]
    assert len(windows) == 5 and all(w["p99_ms"] >= w["median_ms"] > w["cpu_median_ms"] > 0
                                     for w in windows)
    # No creep: the step's own work in the last two minutes is within 1.5 times that of the
    # first two. Its CPU time, not its wall latency: beside other tests the latency follows
    # their load (measured here: a median of 0.44 ms in the first two minutes and 0.73 ms in
    # the last, the machine's load rising in between), while a cost that grows with the run
    # shows in both. The latencies are reported.
    assert windows[-1]["cpu_median_ms"] <= 1.5 * windows[0]["cpu_median_ms"], windows
    assert "step latency median" in done.stdout
