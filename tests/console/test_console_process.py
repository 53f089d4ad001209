"""The console served from a process of its own (`console/process.py`): what the loop hands
over through shared memory reaches a WebSocket client, nothing is handed over while no page is
connected, the process runs below the loop's priority and on CPUs apart from the loop's (given
back when it is suspended or stopped), a slot written over while it was read is not taken, and
a console that cannot start says why in one line."""

import itertools
import json
import os
import socket
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import require_extra, with_simulation
from tiltrack.params import ParameterError
from tiltrack.scenario import load_builtin

TOKEN = "a-token-of-twenty-four-c"


@pytest.fixture(scope="module")
def extras() -> None:
    for module in ("starlette", "uvicorn", "websockets", "cv2"):
        require_extra(module)


def _console(scenario: Any, **kwargs: Any) -> Any:
    from tiltrack.console.operator import ConsoleOperator
    from tiltrack.console.process import ConsoleProcess

    return ConsoleProcess(ConsoleOperator(scenario), TOKEN, **kwargs)


def test_a_newest_slot_written_over_while_read_is_not_taken() -> None:
    from tiltrack.console.process import SLOTS, newest

    header = np.zeros(4, np.int64)
    read = list[int]()
    assert newest(header, 0, 0, read.append) == (0, None) and not read  # nothing new
    header[0] = 7
    assert newest(header, 0, 0, lambda k: ("slot", k)) == (7, ("slot", 7 % SLOTS))
    assert newest(header, 0, 7, read.append) == (7, None)  # taken already

    def writer_comes_round(k: int) -> str:
        header[0] += SLOTS - 1  # the writer filled the next slots meanwhile: it reuses k now
        return "torn"

    header[0] = 8
    assert newest(header, 0, 7, writer_comes_round) == (8, None)

    def writer_one_ahead(k: int) -> str:
        header[0] += SLOTS - 2  # it wrote another slot: k is whole
        return "whole"

    header[0] = 20
    assert newest(header, 0, 8, writer_one_ahead) == (20, "whole")


def test_a_frame_s_meta_record_gives_back_its_frame_info() -> None:
    # Every field a value of its own, so a field written into another's place shows.
    from tiltrack.console.process import FRAME_META, read_meta, write_meta
    from tiltrack.vision.camera import FrameInfo
    from tiltrack.vision.detect import Detection

    frame = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    metas = np.zeros(3, FRAME_META)
    seen = FrameInfo(7, 0.25, frame, Detection(11.0, 12.0, 13.0, (14.0, 15.0, 16.0, 17.0), 0.5),
                     (1.5, 2.5, 3.5, 4.5), np.array([5.5, 6.5, 7.5]), 2, 1.8e9 + 0.125)
    unseen = FrameInfo(8, 0.5, frame, None, (-1.0, -2.0, -3.0, -4.0), None, 1, 1.9e9)
    for k, info in enumerate((seen, unseen)):
        write_meta(info, metas, k)
        back = read_meta(metas[k].copy(), frame)
        for name in ("k", "t", "detection", "robot", "mode", "captured"):
            assert getattr(back, name) == getattr(info, name), name
        assert back.frame is frame
        if info.target is None:
            assert back.target is None
        else:
            np.testing.assert_array_equal(back.target, info.target)


def test_frames_and_state_cross_only_while_a_page_is_connected(extras: None) -> None:
    # A 30 Hz run through rendered frames at real time: with no page nothing is handed over;
    # with one, the frames of the camera's size and the state reach it, each frame a new one,
    # the state at 10 Hz, and a command comes back to the loop's operator.
    import cv2
    from websockets.sync.client import connect

    from tiltrack.cli import _with_vision
    from tiltrack.console.process import CHILD_NICENESS
    from tiltrack.console.server import FRAME_HEADER, PacedOperator
    from tiltrack.sim.loop import run_loop
    from tiltrack.vision.camera import RenderedCamera, camera_seed

    scenario = with_simulation(_with_vision(load_builtin("straight"), "blob"), duration=5.0)
    console = _console(scenario)
    try:
        assert console.pid != os.getpid()
        assert os.getpriority(os.PRIO_PROCESS, console.pid) == min(
            os.getpriority(os.PRIO_PROCESS, 0) + CHILD_NICENESS, 19)
        camera = RenderedCamera(scenario, camera_seed(scenario, 0), console,
                                console.frame_buffer)
        loop = threading.Thread(target=lambda: run_loop([scenario], 1, {0: camera},
                                                        controller=PacedOperator(console)))
        loop.start()
        time.sleep(1.0)  # (paced at real time: 30 steps)
        header = console._shared.header
        assert header[0] == header[1] == 0  # no page: no frame, no state handed over
        frames, states = [], []
        with connect(f"ws://{console.address}/ws?role=operator&token={TOKEN}",
                     open_timeout=10) as ws:
            end = time.monotonic() + 2.0
            while time.monotonic() < end:
                message = ws.recv(timeout=10)
                if isinstance(message, bytes):
                    frames.append(message)
                elif json.loads(message)["type"] == "state":
                    states.append(json.loads(message)["state"])
            ws.send(json.dumps({"type": "stop"}))
            reply: dict[str, Any] = {"type": "state"}
            while reply["type"] == "state":
                message = ws.recv(timeout=10)
                reply = json.loads(message) if isinstance(message, str) else reply
        assert reply == {"type": "done"}
        assert console.operator.stopped
        loop.join(60)
    finally:
        console.stop()
    assert console._child.exitcode == 0
    stamps = [FRAME_HEADER.unpack(data[:FRAME_HEADER.size])[1] for data in frames]
    assert all(b > a for a, b in itertools.pairwise(stamps))
    # Two seconds of the page: >= 25 of the camera's 30 frames a second of robot time (on a
    # loaded machine the paced loop falls behind the wall clock; the frames follow the camera).
    span = stamps[-1] - stamps[0]
    assert span > 0.5 and (len(frames) - 1) / span >= 25.0, (len(frames), span)
    picture = cv2.imdecode(np.frombuffer(frames[0][FRAME_HEADER.size:], np.uint8),
                           cv2.IMREAD_COLOR)
    assert picture.shape == (240, 320, 3)
    assert 15 <= len(states) <= 25  # ten a second
    assert all(states[1:])  # (the first may come before the loop's first state)
    times = [s["t"] for s in states if s]
    assert all(b > a for a, b in itertools.pairwise(times))


def test_a_frame_rendered_into_its_slot_or_copied_is_the_one_handed_over(extras: None) -> None:
    # A simulation's frame is rendered into the slot the console lends (no copy), a live
    # camera's is copied there; either way the slot holds the frame's pixels once handed over.
    from websockets.sync.client import connect

    from tiltrack.cli import _with_vision
    from tiltrack.console.process import SLOTS
    from tiltrack.vision.camera import FrameInfo
    from tiltrack.vision.render import make_scene, render_frame

    scenario = _with_vision(load_builtin("straight"), "blob")
    c = scenario.camera
    scene = make_scene("ball", c.image_width, c.image_height, 3)
    args = (scene, c.fx, c.fy, c.cx, c.cy, c.dy, 0.0, 0.0, 0.0, 0.0, np.array([0.0, 0.0, 2.0]),
            0.0, 0.12, 0.0, 5)
    fresh = render_frame(*args)
    console = _console(scenario)
    try:
        assert console.frame_buffer() is None  # no page: nothing lent
        with connect(f"ws://{console.address}/ws?role=viewer&token={TOKEN}", open_timeout=10):
            while console.frame_buffer() is None:
                console.hand_over()  # (sees the page connected)
                time.sleep(0.01)
            pixels = console._shared.pixels
            for k in range(1, 2 * SLOTS + 1):
                lent = console.frame_buffer()
                frame = render_frame(*args, out=lent) if k % 2 else fresh.copy()
                assert (frame is lent) == bool(k % 2)
                console(FrameInfo(k, k / 30, frame, None, (0.0, 0.0, 0.0, 0.0), None, 0, 0.0))
                console.hand_over()
                assert console._shared.header[0] == k
                np.testing.assert_array_equal(pixels[k % SLOTS], fresh)
                pixels[k % SLOTS] = 0  # (the next time round this slot shows it written anew)
    finally:
        console.stop()
    with pytest.raises(ValueError, match=r"^out: must be a C-contiguous uint8 array of shape "):
        render_frame(*args, out=np.zeros((2, 2, 3), np.uint8))


def test_a_console_that_cannot_start_says_why(extras: None, tmp_path: Any) -> None:
    scenario = load_builtin("static")
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(ParameterError, match=rf"^--port: cannot serve the console on "
                                                 rf"127.0.0.1:{port}$"):
            _console(scenario, port=port)
    from tiltrack.console.operator import ConsoleOperator
    from tiltrack.console.process import ConsoleProcess

    with pytest.raises(ParameterError, match=r"^--host: '0.0.0.0' is beyond loopback: the "
                                             r"console needs a token$"):
        ConsoleProcess(ConsoleOperator(scenario), None, host="0.0.0.0")
    with pytest.raises(ParameterError, match=r"^--certfile: TLS needs --certfile and --keyfile"):
        _console(scenario, certfile=tmp_path / "console.crt")


@pytest.mark.parametrize("signal_name", ["SIGINT", "SIGTERM"])
def test_ctrl_c_stops_a_run_and_its_console_process_cleanly(extras: None, tmp_path: Any,
                                                           signal_name: str) -> None:
    # The terminal's Ctrl-C reaches the console's process too: it leaves the stopping to the
    # run, which writes its partial results and ends the console (no traceback, no shared
    # memory left behind). A process manager's SIGTERM to the run does the same.
    from tests.terminal import Terminal
    from tiltrack.scenario import scenario_to_toml

    path = tmp_path / "long.toml"
    path.write_text(scenario_to_toml(with_simulation(load_builtin("static"), duration=60.0)))
    out = tmp_path / "out"
    term = Terminal(["run", str(path), "--out", str(out), "--console", "--port", "0"], tmp_path)
    term.wait_for(rb"console: http://127\.0\.0\.1:\d+/", 120)
    term.wait_for(rb" [1-9]\d+/1800 ", 120)  # (paced at real time: ten steps or more)
    if signal_name == "SIGINT":
        term.interrupt()
    else:
        term.process.terminate()
    assert term.finish(120) == 130
    assert b"interrupted after" in term.shown
    for said in (b"Traceback", b"KeyboardInterrupt", b"leaked"):
        assert said not in term.shown, term.shown
    summary = json.loads((out / "summary.json").read_text())
    assert summary["partial"] is True


def test_the_console_and_the_loop_get_cpus_apart() -> None:
    from tiltrack.console.process import console_placement

    assert console_placement({0}) is None  # one CPU: nothing to keep apart
    assert console_placement({0, 1}) == ({0}, {1})
    assert console_placement({0, 2, 5}) == ({0, 2}, {5})
    assert console_placement({0, 1}, "none") is None and console_placement({0, 1}, None) is None
    assert console_placement(range(4), {1, 2}) == ({0, 3}, {1, 2})
    for console, got in (({5}, "5"), ({0, 1}, "0,1"), (set(), "none")):
        with pytest.raises(ParameterError, match=rf"^--console-cpus: must be some of this "
                                                 rf"process's CPUs \(0,1\), leaving one or "
                                                 rf"more to the loop; got {got}$"):
            console_placement({0, 1}, console)
    with pytest.raises(ParameterError, match=r"^--console-cpus: must be 'auto', 'none' or CPU "
                                             r"numbers; got 'last'$"):
        console_placement({0, 1}, "last")


@given(st.sets(st.integers(0, 63), min_size=1), st.data())
def test_a_placement_shares_out_the_cpus_it_was_given(available: set[int], data: Any) -> None:
    from tiltrack.console.process import console_placement

    chosen: Any = "auto"
    if len(available) > 1 and data.draw(st.booleans()):  # some, leaving one or more
        chosen = data.draw(st.sets(st.sampled_from(sorted(available)), min_size=1,
                                   max_size=len(available) - 1))
    placement = console_placement(available, chosen)
    if placement is None:
        assert len(available) == 1
        return
    loop, console = placement
    assert loop and console and not loop & console and loop | console == available
    assert console == ({max(available)} if chosen == "auto" else chosen)


def _affinities(pid: int) -> set[frozenset[int]]:
    return {frozenset(os.sched_getaffinity(int(tid))) for tid in os.listdir(f"/proc/{pid}/task")}


def _process_state(pid: int) -> str:
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]


def _stopped_within(pid: int, stopped: bool, seconds: float = 10.0) -> bool:
    """Whether the process is stopped (or running) by `seconds`: a signal takes effect when the
    kernel next schedules it, which on a loaded machine is not at once."""
    deadline = time.monotonic() + seconds
    while (_process_state(pid) == "T") != stopped:
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="pins CPUs: Linux only")
def test_the_console_runs_apart_from_the_loop_until_suspended_or_stopped(extras: None) -> None:
    # Every thread of the console's process on its CPUs, every thread here (one started
    # meanwhile too) and OpenCV's on the others; suspended, the console's process is stopped,
    # takes nothing and the loop has all the CPUs back; stopped (even suspended), it ends and
    # everything is as it was.
    import cv2
    from websockets.sync.client import connect

    from tiltrack.cli import _with_vision
    from tiltrack.console.process import console_placement

    scenario = _with_vision(load_builtin("straight"), "blob")
    before, opencv = frozenset(os.sched_getaffinity(0)), cv2.getNumThreads()
    expected = console_placement(before)
    console = _console(scenario)
    try:
        assert console.placement == expected
        if expected is None:  # one CPU: nothing is pinned
            assert _affinities(os.getpid()) == {before} == _affinities(console.pid)
            return
        loop_cpus, console_cpus = expected
        assert _affinities(console.pid) == {console_cpus}
        started = threading.Thread(target=time.sleep, args=(0.5,))
        started.start()
        assert _affinities(os.getpid()) == {loop_cpus}
        assert cv2.getNumThreads() == len(loop_cpus)
        started.join()
        with connect(f"ws://{console.address}/ws?role=viewer&token={TOKEN}", open_timeout=10):
            while console.frame_buffer() is None:
                console.hand_over()  # (sees the page connected)
                time.sleep(0.01)
            console.suspend()
            assert _stopped_within(console.pid, True)
            console.hand_over()
            assert console.frame_buffer() is None  # nothing handed over while suspended
            assert _affinities(os.getpid()) == {before} and cv2.getNumThreads() == opencv
            console.resume()
            assert _stopped_within(console.pid, False)
            console.hand_over()
            assert console.frame_buffer() is not None
            assert _affinities(os.getpid()) == {loop_cpus}
            console.suspend()
    finally:
        console.stop()
        console.stop()  # (again: nothing more)
    assert console._child.exitcode == 0
    assert _affinities(os.getpid()) == {before} and cv2.getNumThreads() == opencv


def test_console_cpus_not_this_process_s_are_refused(extras: None) -> None:
    with pytest.raises(ParameterError, match=r"^--console-cpus: must be some of this "
                                             r"process's CPUs .*; got 4096$"):
        _console(load_builtin("static"), cpus={4096})
