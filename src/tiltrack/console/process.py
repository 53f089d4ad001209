"""The console served from a process of its own, for a loop in this one (`tiltrack run
--console`, `tiltrack live --console`).

The server (uvicorn, the WebSockets, talk's WebRTC), the page's state and the frames' overlay
and JPEG are made in a child process, at a lower priority, so they share neither the loop's
interpreter lock nor its priority. What the loop does for it is small, makes no system call
and never waits:
- each frame (only while a page is connected) goes in shared memory, one of `SLOTS` slots in
  turn: a simulation's camera renders it there (`ConsoleProcess.frame_buffer`), a live one's
  is copied; a `FRAME_META` record of its detection and state goes beside it (a tuple
  assigned at once: field by field took five times as long);
- each step's STEP_OUTPUT record, with the stop and the pause, goes in a `STEP_STATE` slot;
- when the loop is about to wait for its next period (`ConsoleProcess.hand_over`, which
  `PacedOperator` calls), the numbers of the newest ones are written in the header.
The child looks every `POLL_S` and takes the newest of each: its work (the page's state, the
overlay, the JPEG, the sending, a browser's own on this machine) falls in the loop's wait.

Being in the wait was not enough. The loop sleeps most of each period, and the scheduler often
ran the console on the loop's CPU: the loop's next step then ran slower, by how much changing
from run to run (at 320 x 240 on this two-core machine, up to x1.14). So while it serves, the
console's process runs on a CPU of its own and the loop's threads on the others
(`console_placement`), OpenCV's with them: x0.985 to x1.025 in 13 runs at 640 x 480 and
320 x 240 (`benchmarks/bench_console.py`; the README gives each).

Measured in the loop on this two-core machine, at 320 x 240 (a step of 1.6 to 1.9 ms), and
not done for that: pickling the frame's detection (its numpy scalars), 0.13 ms; the page's
state made and written as JSON, 0.06 ms; a semaphore posted to wake the child (a system call,
an interrupt to the other core), 0.05 ms; the frame copied, 0.03 ms (0.1 ms at 640 x 480).

The operator stays in the loop's process (`operator.ConsoleOperator`): the child sends each
command over a pipe and a thread here applies it and answers (the reason of a refusal, and the
settings now, which the page's state and overlay show). A click's aim reads the newest frame
here.

A slot is written while the child may read an older one: the child copies a slot and takes it
only if the writer has not come round to that slot meanwhile (`newest`, a seqlock of `SLOTS`
slots). The header is read and written with no fence, so on a weakly ordered CPU (ARM) the
page may rarely show a torn frame or state: the page only, never what the loop does.
"""

import dataclasses
import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Collection, Sequence
from multiprocessing.connection import Connection
from multiprocessing.shared_memory import SharedMemory
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiltrack.control.controller import STEP_OUTPUT
from tiltrack.params import ParameterError, Scenario
from tiltrack.vision.camera import FrameInfo, Sink

__all__ = ["CHILD_NICENESS", "FRAME_META", "POLL_S", "SLOTS", "STEP_STATE", "ConsoleProcess",
           "console_placement", "newest", "read_meta", "write_meta"]

SLOTS = 3  # frame and state slots in shared memory, written in turn
CHILD_NICENESS = 10  # the console's process: below the loop's priority (robot first)
POLL_S = 0.004  # the child looks for a new frame and state this often [s]
# The header: what the loop writes (the newest numbers) and what the child writes (the pages
# connected), a cache line each (64 bytes), so neither's write takes the other's line.
_FRAME_SEQ, _STATE_SEQ = 0, 1
_CLIENTS = 8
_HEADER_WORDS = 16

STEP_STATE = np.dtype([  # one controller step, as the page's state is made of it
    ("t", np.float64), ("record", STEP_OUTPUT), ("stopped", np.bool_), ("paused", np.bool_)])


FRAME_META = np.dtype([  # what a frame's overlay draws, beside its pixels (`FrameInfo`)
    ("k", np.int64), ("t", np.float64), ("captured", np.float64), ("mode", np.int64),
    ("robot", np.float64, 4), ("has_target", np.bool_), ("target", np.float64, 3),
    ("detected", np.bool_), ("u", np.float64), ("v", np.float64), ("width", np.float64),
    ("box", np.float64, 4), ("confidence", np.float64)])


def console_placement(available: Collection[int], console: str | Collection[int] | None = "auto"
                      ) -> tuple[frozenset[int], frozenset[int]] | None:
    """The CPUs the loop's process and the console's run on, kept apart.

    The console's work is done between the loop's steps, yet on the loop's CPU it made the
    loop's next steps up to 14 % slower (at 320 x 240 on a two-core machine; within 3 % apart,
    `benchmarks/bench_console.py`).

    Parameters
    ----------
    available : collection of int
        The CPUs this process may run on (`os.sched_getaffinity`).
    console : str, collection of int or None
        "auto": with two CPUs or more, the console gets the highest-numbered one and the loop
        the rest; with one, nothing is pinned. "none" or None: nothing is pinned. CPUs: the
        console's, some of `available`, the rest the loop's.

    Returns
    -------
    tuple of (frozenset of int, frozenset of int), or None
        The loop's CPUs and the console's; None: neither is pinned.

    Raises
    ------
    ParameterError
        `console` names a CPU not in `available`, none, or all of them (the loop needs one);
        one line.
    """
    cpus = frozenset(available)
    if console is None or console == "none" or (console == "auto" and len(cpus) < 2):
        return None
    if isinstance(console, str):
        if console != "auto":
            raise ParameterError(f"--console-cpus: must be 'auto', 'none' or CPU numbers; got "
                                 f"{console!r}")
        chosen = frozenset([max(cpus)])
    else:
        chosen = frozenset(console)
    if not chosen or not chosen < cpus:
        raise ParameterError(f"--console-cpus: must be some of this process's CPUs "
                             f"({_cpu_list(cpus)}), leaving one or more to the loop; got "
                             f"{_cpu_list(chosen) or 'none'}")
    return cpus - chosen, chosen


def _cpu_list(cpus: Collection[int]) -> str:
    return ",".join(str(c) for c in sorted(cpus))


def _can_pin() -> bool:
    return hasattr(os, "sched_setaffinity") and os.path.isdir("/proc/self/task")


def _pin_threads(cpus: Collection[int]) -> None:
    """Every thread of this process onto `cpus` (a thread started later takes its starter's)."""
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(tid), cpus)
        except ProcessLookupError:  # it ended meanwhile
            pass


def _opencv_threads(count: int | None) -> int | None:
    """Set OpenCV's threads (None: leave them); the count before. None: no OpenCV."""
    try:
        import cv2
    except ImportError:
        return None
    before = int(cv2.getNumThreads())
    if count is not None:
        cv2.setNumThreads(count)
    return before


def write_meta(info: FrameInfo, metas: np.ndarray, k: int) -> None:
    """Write a frame's all but its pixels into record `k` of `metas` (one assignment of a
    tuple in `FRAME_META`'s order: a fifth of the time of one field after another).

    Parameters
    ----------
    info : FrameInfo
    metas : ndarray of FRAME_META
    k : int
    """
    found, target = info.detection, info.target
    nan4 = (np.nan,) * 4
    metas[k] = (info.k, info.t, info.captured, info.mode, info.robot, target is not None,
                (np.nan,) * 3 if target is None else target, found is not None,
                *((np.nan,) * 3 if found is None else (found.u, found.v, found.width)),
                nan4 if found is None else found.box,
                np.nan if found is None else found.confidence)


def read_meta(record: np.ndarray, frame: NDArray[np.uint8]) -> FrameInfo:
    """The `FrameInfo` that a `FRAME_META` record and the frame's pixels make (`write_meta`).

    Parameters
    ----------
    record : ndarray of FRAME_META, shape ()
    frame : ndarray, shape (h, w, 3), uint8

    Returns
    -------
    FrameInfo
    """
    from tiltrack.vision.detect import Detection

    found = None
    if record["detected"]:
        box = tuple(float(b) for b in record["box"])
        found = Detection(float(record["u"]), float(record["v"]), float(record["width"]),
                          (box[0], box[1], box[2], box[3]), float(record["confidence"]))
    robot = tuple(float(r) for r in record["robot"])
    return FrameInfo(int(record["k"]), float(record["t"]), frame, found,
                     (robot[0], robot[1], robot[2], robot[3]),
                     record["target"].copy() if record["has_target"] else None,
                     int(record["mode"]), float(record["captured"]))


@dataclasses.dataclass(frozen=True)
class _Layout:
    """Where things are in the shared memory: the header, then the frames' pixels, their
    metas and the steps, `SLOTS` of each."""

    shape: tuple[int, int, int]  # a frame's (height, width, 3); (0, 0, 3): no frames

    @property
    def frame_bytes(self) -> int:
        return int(np.prod(self.shape))

    @property
    def metas_at(self) -> int:
        return _HEADER_WORDS * 8 + SLOTS * self.frame_bytes

    @property
    def states_at(self) -> int:
        return self.metas_at + SLOTS * FRAME_META.itemsize

    @property
    def size(self) -> int:
        return self.states_at + SLOTS * STEP_STATE.itemsize


class _Shared:
    """The shared memory's views (numpy arrays on it), as both processes see them."""

    def __init__(self, memory: SharedMemory, layout: _Layout) -> None:
        self.memory, self.layout = memory, layout
        buf = memory.buf
        self.header = np.ndarray((_HEADER_WORDS,), np.int64, buf, 0)
        self.pixels = np.ndarray((SLOTS, *layout.shape), np.uint8, buf, _HEADER_WORDS * 8)
        self.metas = np.ndarray((SLOTS,), FRAME_META, buf, layout.metas_at)
        self.states = np.ndarray((SLOTS,), STEP_STATE, buf, layout.states_at)

    def close(self) -> None:
        del self.header, self.pixels, self.metas, self.states  # (views hold the buffer)
        self.memory.close()


class ConsoleProcess:
    """The loop's side of a console served by a process of its own: what `PacedOperator`
    publishes to (a `server.StatePublisher`) and the camera's sink.

    Parameters
    ----------
    operator : ConsoleOperator
        The loop's operator; the console's commands are applied to it here.
    token : str or None
        The token every request must show (`access.console_token`); None: none.
    host, port : str, int
        Where to serve (`server.serve`: beyond loopback only with a token; 0: any port).
    certfile, keyfile : Path, optional
        TLS (`server.check_tls`).
    talk : TalkSettings, optional
        The robot's side of talk (`tiltrack.console.talk`); None: no sound.
    then : Sink, optional
        Another sink that gets each frame first (a video of the run).
    niceness : int
        Added to the console process's niceness (`os.nice`): its priority below the loop's.
    cpus : str, collection of int or None
        Where the console's process runs, apart from the loop (`console_placement`): "auto",
        "none" or its CPUs. While it serves, every thread of this process (the loop's) is
        pinned to the other CPUs, and OpenCV here uses as many threads as those (its pool
        would put two on one CPU); `stop` gives both back. Where the system cannot pin (not
        Linux), "auto" pins nothing.
    start_timeout : float
        Seconds to wait for the console to listen [s].
    allow_hosts : sequence of str
        Host names it answers to besides loopback's and `host` (`server.serve`).

    Attributes
    ----------
    operator : ConsoleOperator
    address, url : str
        'host:port' bound, and the page's address (`server.RunningConsole`).
    detector_of : object or None
        What holds the detector a click re-colours (`attach`); None: clicks are refused.
    placement : tuple of (frozenset of int, frozenset of int), or None
        The loop's CPUs and the console's (`console_placement`); None: neither is pinned.

    Raises
    ------
    ParameterError
        As `server.serve`: TLS files that do not load, no token beyond loopback, an address
        that cannot be bound; `cpus` as `console_placement`, or CPUs named where the system
        cannot pin; one line.
    """

    def __init__(self, operator: Any, token: str | None, host: str = "127.0.0.1",
                 port: int = 0, certfile: Path | None = None, keyfile: Path | None = None,
                 talk: Any = None, then: Sink | None = None,
                 niceness: int = CHILD_NICENESS, cpus: str | Collection[int] | None = "auto",
                 start_timeout: float = 30.0, allow_hosts: Sequence[str] = ()) -> None:
        from tiltrack.console.server import check_tls

        check_tls(certfile, keyfile)
        if _can_pin():
            self.placement = console_placement(os.sched_getaffinity(0), cpus)
        elif cpus not in (None, "none", "auto"):
            raise ParameterError("--console-cpus: this system cannot pin a process to CPUs; "
                                 "give 'auto' or 'none'")
        else:
            self.placement = None
        self._unpinned: tuple[frozenset[int], int | None] | None = None  # (CPUs, OpenCV's)
        self._suspended = self._stopped = False
        self.operator, self.then = operator, then
        self.detector_of: Any = None
        self._latest: FrameInfo | None = None
        self._watched = False  # a page is connected (as of the last hand-over)
        self._lent: NDArray[np.uint8] | None = None  # the slot a frame is rendered into
        # The numbers of the newest frame and step written, and of those handed over.
        self._frame_seq = self._state_seq = self._frame_out = self._state_out = 0
        camera = operator.scenario.camera
        detecting = operator.scenario.vision.detector != "none"
        layout = _Layout((camera.image_height, camera.image_width, 3) if detecting
                         else (0, 0, 3))
        self._shared = _Shared(SharedMemory(create=True, size=layout.size), layout)
        self._shared.header[:] = 0
        context = multiprocessing.get_context("spawn")  # no forked copy of the loop's threads
        control, child_control = context.Pipe()
        commands, child_commands = context.Pipe()
        self._control, self._commands = control, commands
        self._child = context.Process(
            target=_child_main, name="tiltrack-console", daemon=True,
            args=(child_control, child_commands, self._shared.memory.name, layout,
                  operator.scenario, token, talk, host, port, certfile, keyfile, niceness,
                  None if self.placement is None else self.placement[1], tuple(allow_hosts)))
        self._child.start()
        child_control.close()
        child_commands.close()
        try:
            if not control.poll(start_timeout):
                raise ParameterError(f"--port: the console did not start serving on "
                                     f"{host}:{port} within {start_timeout:g} s")
            kind, *said = control.recv()
        except (EOFError, OSError):
            self._child.join(10)
            kind, said = "error", [f"--console: the console's process ended at its start "
                                   f"(exit code {self._child.exitcode})"]
        except ParameterError:
            self._end_child()
            raise
        if kind != "ready":
            self._end_child()
            raise ParameterError(said[0])
        self.address, self.url = said
        self._pin_loop()
        self._applier = threading.Thread(target=self._apply_commands, daemon=True,
                                         name="tiltrack-console-commands")
        self._applier.start()

    @property
    def pid(self) -> int | None:
        """The console process's id."""
        return self._child.pid

    @property
    def clients(self) -> int:
        """The pages connected now (the child's count)."""
        return int(self._shared.header[_CLIENTS])

    def publish_step(self, t: float, record: NDArray[np.void]) -> None:
        """The loop's newest step (`server.StatePublisher`), for the page while one is
        connected; never blocks the loop.

        Parameters
        ----------
        t : float
            Its time [s].
        record : ndarray of STEP_OUTPUT, shape ()
        """
        if not self._watched:
            return
        self._state_seq = self._state_out + 1
        self._shared.states[self._state_seq % SLOTS] = (t, record, self.operator.stopped,
                                                        self.operator.paused)

    def frame_buffer(self) -> NDArray[np.uint8] | None:
        """Where the camera may render its next frame (`RenderedCamera`'s `buffers`): the next
        slot, while a page is connected (the frame then needs no copy); else None.

        Returns
        -------
        ndarray, shape (h, w, 3), uint8, or None
        """
        if not self._watched or not self._shared.layout.frame_bytes:
            return None
        lent: NDArray[np.uint8] = self._shared.pixels[(self._frame_out + 1) % SLOTS]
        self._lent = lent
        return lent

    def __call__(self, info: FrameInfo) -> None:
        """The camera's sink: a frame for the page, while one is connected (copied into the
        next slot, unless rendered there: `frame_buffer`).

        Parameters
        ----------
        info : FrameInfo
        """
        if self.then is not None:
            self.then(info)
        self._latest = info
        shared = self._shared
        if not self._watched or info.frame.shape != shared.layout.shape:
            return
        self._frame_seq = self._frame_out + 1
        write_meta(info, shared.metas, self._frame_seq % SLOTS)
        if info.frame is not self._lent:
            shared.pixels[self._frame_seq % SLOTS] = info.frame
        self._lent = None

    def hand_over(self) -> None:
        """The loop is about to wait for its next period: show the child the newest frame and
        step written (the numbers in the header; it looks every `POLL_S`), and see whether a
        page is connected (the frames and steps until the next hand-over are written only
        then)."""
        header = self._shared.header
        if self._frame_seq != self._frame_out:
            self._frame_out = header[_FRAME_SEQ] = self._frame_seq
        if self._state_seq != self._state_out:
            self._state_out = header[_STATE_SEQ] = self._state_seq
        self._watched = not self._suspended and int(header[_CLIENTS]) > 0

    def suspend(self) -> None:
        """Stop the console's process (SIGSTOP: it takes no CPU time, its pages freeze) and
        hand it nothing from the next hand-over on; the loop gets back all of its CPUs. What
        a run without the console is, on the same loop: the benchmark's baseline."""
        if self._suspended:
            return
        self._suspended = True
        self._watched = False
        self._unpin_loop()
        self._signal(signal.SIGSTOP)

    def resume(self) -> None:
        """Undo `suspend`: the console's process runs and serves again, apart from the loop."""
        if not self._suspended:
            return
        self._signal(signal.SIGCONT)
        self._suspended = False
        self._pin_loop()

    def _signal(self, number: int) -> None:
        if self._child.pid is not None and self._child.exitcode is None:
            os.kill(self._child.pid, number)

    def _pin_loop(self) -> None:
        if self.placement is None or self._unpinned is not None:
            return
        loop = self.placement[0]
        self._unpinned = (frozenset(os.sched_getaffinity(0)), _opencv_threads(len(loop)))
        _pin_threads(loop)

    def _unpin_loop(self) -> None:
        if self._unpinned is None:
            return
        cpus, opencv = self._unpinned
        _pin_threads(cpus)
        _opencv_threads(opencv)
        self._unpinned = None

    def attach(self, holder: Any) -> None:
        """Let a click on the page re-colour `holder`'s blob detector (`aim`).

        Parameters
        ----------
        holder : object
            What holds the detector (its ``detector`` attribute): a camera.
        """
        self.detector_of = holder
        self.operator.aim = self.aim

    def aim(self, pixel: tuple[float, float]) -> str | None:
        """Set the blob detector's colour to the one about a clicked pixel of the newest
        frame (`frames.aim_blob`).

        Parameters
        ----------
        pixel : tuple of 2 float
            (u, v) [px].

        Returns
        -------
        str or None
            None when done; else why not, in one line.
        """
        from tiltrack.console.frames import aim_blob

        latest = self._latest
        return aim_blob(self.detector_of, None if latest is None else latest.frame, pixel)

    def _apply_commands(self) -> None:
        # The child's commands, one at a time (the operator's lock keeps them off a step).
        while True:
            try:
                command = self._commands.recv()
            except (EOFError, OSError):
                return
            reason = self.operator.apply(command)
            try:
                self._commands.send((reason, self.operator.scenario))
            except OSError:
                return

    def _end_child(self) -> None:
        self._stopped = True
        self._unpin_loop()
        if self._suspended:  # it must run to hear "stop"
            self._signal(signal.SIGCONT)
            self._suspended = False
        try:
            self._control.send(("stop",))
        except OSError:
            pass
        self._child.join(10)
        if self._child.is_alive():
            self._child.terminate()
            self._child.join(5)
        for end in (self._control, self._commands):
            end.close()
        self._shared.close()
        self._shared.memory.unlink()

    def stop(self) -> None:
        """Stop serving: the console's process ends, the shared memory is freed, this process's
        threads and OpenCV get back the CPUs they had. Again: nothing more."""
        if self._stopped:
            return
        self._end_child()
        self._applier.join(10)


class _LinkedOperator:
    """The child's stand-in for the loop's operator: a command goes over the pipe and its
    answer comes back (the server calls it from worker threads: one at a time)."""

    def __init__(self, commands: Connection, scenario: Scenario) -> None:
        self.scenario = scenario
        self._commands = commands
        self._lock = threading.Lock()

    def apply(self, command: Any) -> str | None:
        with self._lock:
            try:
                self._commands.send(command)
                reason, self.scenario = self._commands.recv()
            except (EOFError, OSError):
                return "robot: its loop has ended"
        return reason  # type: ignore[no-any-return]


def _child_main(control: Connection, commands: Connection, memory_name: str, layout: _Layout,
                scenario: Scenario, token: str | None, talk: Any, host: str, port: int,
                certfile: Path | None, keyfile: Path | None, niceness: int,
                cpus: frozenset[int] | None, allow_hosts: tuple[str, ...]) -> None:
    """The console's process: serve, take the loop's frames and steps, until told to stop
    (or the loop's process is gone)."""
    # A Ctrl-C at the terminal reaches the whole process group: the loop's process takes it
    # and stops this one.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.nice(niceness)
    if cpus is not None:  # (numpy's BLAS threads have started: the threads to come take it)
        _pin_threads(cpus)
        _opencv_threads(len(cpus))
    from tiltrack.console.frames import ConsoleFrames
    from tiltrack.console.server import ConsoleHub, serve

    shared = _Shared(SharedMemory(memory_name), layout)
    robot_talk = None
    if talk is not None:
        from tiltrack.console.talk import RobotTalk

        robot_talk = RobotTalk(talk)
    hub = ConsoleHub(_LinkedOperator(commands, scenario), token, talk=robot_talk)
    frames = ConsoleFrames(hub, scenario) if layout.frame_bytes else None
    try:
        running = serve(hub, host, port, certfile=certfile, keyfile=keyfile,
                        allow_hosts=allow_hosts)
    except ParameterError as exc:
        control.send(("error", str(exc)))
        shared.close()
        return
    control.send(("ready", running.address, running.url))
    done = threading.Event()
    taker = threading.Thread(target=_take_handovers, args=(shared, hub, frames, done),
                             daemon=True, name="tiltrack-console-handovers")
    taker.start()
    try:
        control.recv()  # "stop", or EOF: the loop's process is gone
    except (EOFError, OSError):
        pass
    done.set()
    taker.join(10)
    if frames is not None:
        frames.close()
    running.stop()
    shared.close()


def newest(header: np.ndarray, field: int, taken: int,
           read: Callable[[int], Any]) -> tuple[int, Any]:
    """The newest of what the loop wrote in `SLOTS` slots, if not taken yet and not written
    over while it was read (a seqlock).

    Parameters
    ----------
    header : ndarray of int64
        The shared header: `header[field]` is the number of the newest one written.
    field : int
        Which one: the frames' or the states' number.
    taken : int
        The number of the one taken last.
    read : callable
        Copies slot `k` out of the shared memory.

    Returns
    -------
    tuple of (int, object or None)
        Its number, and what `read` gave; None: nothing new, or it was written over while
        being read (the writer came round to its slot: the next one is newer).
    """
    seq = int(header[field])
    if seq == taken:
        return taken, None
    copied = read(seq % SLOTS)
    # The writer fills slot (seq + SLOTS) % SLOTS = seq % SLOTS only once seq + SLOTS - 1 is out.
    if int(header[field]) - seq >= SLOTS - 1:
        return seq, None
    return seq, copied


def _take_handovers(shared: _Shared, hub: Any, frames: Any, done: threading.Event) -> None:
    """The child's thread: the newest step and frame the loop handed over, to the hub."""
    from tiltrack.console.operator import step_state

    state_seq = frame_seq = 0
    while not done.wait(POLL_S):
        if shared.header[_CLIENTS] != hub.clients:
            shared.header[_CLIENTS] = hub.clients
        state_seq, step = newest(shared.header, _STATE_SEQ, state_seq,
                                 lambda k: shared.states[k].copy())
        if step is not None:
            hub.publish(step_state(float(step["t"]), step["record"], hub.operator.scenario,
                                   bool(step["stopped"]), bool(step["paused"])))
        if frames is not None:
            frame_seq, frame = newest(shared.header, _FRAME_SEQ, frame_seq, lambda k: read_meta(
                shared.metas[k].copy(), shared.pixels[k].copy()))
            if frame is not None:
                frames(frame)
