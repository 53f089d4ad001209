"""Long commands show progress on a terminal (and none when piped); an interrupted run writes
what it had simulated, marked partial, atomically."""

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from tests.conftest import require_extra
from tests.terminal import Terminal
from tiltrack.scenario import load_builtin

BAR = b"step/s]"  # tqdm's rate field, shown once a step is done


def test_a_run_shows_progress_on_a_terminal(tmp_path: Path) -> None:
    term = Terminal(["run", "static", "--out", str(tmp_path / "out")], tmp_path)
    assert term.finish(300) == 0
    assert BAR in term.shown and b"static:" in term.shown
    assert (tmp_path / "out" / "summary.json").exists()


def test_a_piped_run_shows_no_progress(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, "-m", "tiltrack.cli", "run", "static", "--out",
                           str(tmp_path / "out")], capture_output=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert b"step/s" not in done.stderr and b"\r" not in done.stderr + done.stdout
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["partial"] is False


def test_an_interrupted_run_writes_its_partial_results(tmp_path: Path) -> None:
    # Seen through rendered frames, a run takes long enough to be interrupted in the middle
    # (the compiled loop does a run without pixels in milliseconds).
    require_extra("cv2")
    out = tmp_path / "out"
    term = Terminal(["run", "face", "--out", str(out)], tmp_path)
    planned = load_builtin("face").simulation.n_steps
    term.wait_for(rb" [1-9]\d{2,}/%d " % planned, 300)  # a hundred steps done or more
    term.interrupt()
    assert term.finish(120) == 130
    assert b"interrupted after" in term.shown and b"Traceback" not in term.shown
    summary = json.loads((out / "summary.json").read_text())
    assert summary["partial"] is True
    done = summary["steps_done"]
    assert 100 <= done < summary["steps_planned"] == planned
    trace = np.genfromtxt(out / "trace.csv", delimiter=",", names=True)
    assert trace.shape == (done,)
    assert np.allclose(np.diff(trace["t"]), 1 / 30)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging left
    # The loop never tallied its last step: no tallied metrics, none made up from the trace.
    metrics = summary["metrics"]
    assert metrics["tallied"] is None and metrics["time_lost_s"] is None


def test_a_deferred_ctrl_c_comes_from_the_next_update() -> None:
    # `run` and `live` take Ctrl-C at a step's end, inside the loop that writes what was done:
    # a signal landing anywhere else (in a library, a finalizer) is never swallowed.
    import os
    import signal

    import pytest

    from tiltrack.progress import progress_bar

    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        with progress_bar(10, "test", shown=False, defer_interrupt=True) as update:
            update(1)
            os.kill(os.getpid(), signal.SIGINT)  # noted, not raised here
            seen = sum(range(1000))  # the program goes on to the next update
            assert seen == 499500
            update(2)
            raise AssertionError("the update did not raise")  # pragma: no cover
    assert signal.getsignal(signal.SIGINT) is before
    with pytest.raises(KeyboardInterrupt):  # a second Ctrl-C before the update: at once
        with progress_bar(10, "test", shown=False, defer_interrupt=True):
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGINT)
            raise AssertionError("the second Ctrl-C did not raise")  # pragma: no cover
    assert signal.getsignal(signal.SIGINT) is before


def test_a_first_compile_is_announced_and_a_cached_one_is_not(
        tmp_path: Path, monkeypatch: Any, capsys: Any) -> None:
    # `_jit.is_cached` on a kernel of its own cache folder: False before its first call,
    # True after; the CLI's line comes exactly when the kernels a command needs are not cached.
    import tiltrack._jit as jit
    from tiltrack.cli import _compile_notice, _parser
    from tiltrack.sim import loop

    monkeypatch.setenv("TILTRACK_KERNEL_CACHE", str(tmp_path / "cache"))

    def double(x: float) -> float:
        return 2.0 * x

    kernel = jit.compiled_kernel(sys.modules[__name__])(double)
    assert not jit.is_cached(kernel)
    assert kernel(1.5) == 3.0
    assert jit.is_cached(kernel)
    for cached in (False, True):
        monkeypatch.setattr(loop, "kernels_cached", lambda phases, c=cached: c)
        for argv in (["paper", "--out", "x"], ["run", "static", "--world", "mujoco", "--out",
                                               "x"]):
            _compile_notice(_parser().parse_args(argv))
            said = capsys.readouterr().err
            assert (said == "tiltrack: compiling the kernels (once, 45-90 s)\n") != cached
            assert cached or said.count("\n") == 1
    _compile_notice(_parser().parse_args(["scenarios"]))  # nothing to compile: no line
    assert capsys.readouterr().err == ""
    # With the console, its operator's one-robot step is compiled before its address shows.
    from tiltrack.control import controller

    monkeypatch.setattr(controller, "kernels_cached", lambda: False)
    _compile_notice(_parser().parse_args(["run", "static", "--console", "--out", "x"]))
    assert "compiling the kernels" in capsys.readouterr().err
    _compile_notice(_parser().parse_args(["run", "static", "--out", "x"]))
    assert capsys.readouterr().err == ""
