"""The console's page in a real headless Chromium (tests/browser.py) against a real server, in
its own process, and a simulation paced at real time: offline, the video at its frame rate, the
plots, the emergency stop within 100 ms, a changed set point reaching the controller, one
operator."""

import hashlib
import os
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.browser import chromium, open_console, wait_for
from tests.conftest import require_extra, with_simulation
from tiltrack.params import Scenario
from tiltrack.scenario import load_builtin

TOKEN = "a-token-of-twenty-four-c"


@pytest.fixture(scope="module")
def extras() -> None:
    for module in ("starlette", "uvicorn", "websockets", "selenium"):
        require_extra(module)


@dataclass
class Console:
    address: str
    hub: Any
    # (wall time the step returned [s], t [s], command (v, w, w_t), features the law used
    # (NaN: none) [px]), one per step
    steps: list[tuple[float, float, tuple[float, ...], tuple[float, ...]]] = field(
        default_factory=list)
    trace: list[Any] = field(default_factory=list)
    camera: Any = None

    @property
    def url(self) -> str:
        return f"http://{self.address}/"  # as `tiltrack run --console` prints it


@contextmanager
def console(scenario: Scenario, vision: bool = False) -> Iterator[Console]:
    """A console served from its own process (as `tiltrack run --console` serves it) whose
    operator drives `scenario` at real time in a thread."""
    from tiltrack.console.operator import ConsoleOperator
    from tiltrack.console.process import ConsoleProcess
    from tiltrack.console.server import PacedOperator
    from tiltrack.sim.loop import run_loop

    hub = ConsoleProcess(ConsoleOperator(scenario), TOKEN)
    shared = Console(hub.address, hub)
    finished = threading.Event()  # the test is done: the rest of the run goes unpaced

    class Recording(PacedOperator):
        def step(self, t: float, *args: Any) -> Any:
            out = super().step(t, *args)
            shared.steps.append((time.time(), t, tuple(out[0]["command"]),
                                 tuple(out[0]["features"])))
            return out

    cameras = {}
    if vision:
        from tiltrack.vision.camera import RenderedCamera, camera_seed

        shared.camera = cameras[0] = RenderedCamera(scenario, camera_seed(scenario, 0), hub,
                                                            hub.frame_buffer)
        hub.attach(shared.camera)
    paced = Recording(hub, sleep=lambda seconds: finished.wait(seconds))
    loop = threading.Thread(target=lambda: shared.trace.append(
        run_loop([scenario], 1, cameras, controller=paced)[0]), daemon=True)
    loop.start()
    try:
        yield shared
    finally:
        hub.operator.apply(_stop())  # (a loop still running stops at once)
        finished.set()
        loop.join(120)
        hub.stop()


def _stop() -> Any:
    from tiltrack.console.protocol import Command

    return Command("stop")


def _canvas_digest(driver: Any, element: str) -> str:
    data = driver.execute_script(f"return document.getElementById('{element}').toDataURL()")
    return hashlib.sha256(data.encode()).hexdigest()


def _reply_after(driver: Any, count: int) -> dict[str, Any]:
    """The page's reply number `count` (from 1) once it has come."""
    return wait_for(driver, f"return window.tiltrack.replies[{count - 1}] || null")  # type: ignore[no-any-return]


def test_the_page_loads_offline_and_shows_the_camera_plots_and_state(
        extras: None, tmp_path: Path) -> None:
    # A 30 Hz run through the blob detector's rendered frames, paced at real time.
    require_extra("cv2")
    from tiltrack.cli import _with_vision
    from tiltrack.vision.detect import BlobDetector

    scenario = with_simulation(_with_vision(load_builtin("straight"), "blob"), duration=14.0)
    with console(scenario, vision=True) as c, chromium() as driver:
        # The page asks for its token; a wrong one is refused and nothing reaches the page.
        driver.get(c.url)
        wait_for(driver, "return !document.getElementById('sign-in').hidden")
        driver.find_element("id", "token").send_keys(f"wrong-{TOKEN}\n")
        wait_for(driver, "return document.getElementById('sign-in-note').textContent"
                 " === 'token refused'")
        assert driver.execute_script("return window.tiltrack.frames + window.tiltrack.states") \
            == 0
        driver.find_element("id", "token").send_keys(f"{TOKEN}\n")
        wait_for(driver, "return window.tiltrack.frames > 10")
        assert "token" not in driver.current_url
        assert driver.find_element("id", "sign-in").get_attribute("hidden") is not None
        loaded = driver.execute_script(
            "return performance.getEntriesByType('resource').map((e) => e.name)")
        assert loaded and all(url.startswith(f"http://{c.address}/") for url in loaded), loaded
        assert driver.find_element("id", "role").text == "operator"

        # The video: frames painted at >= 25 of the camera's 30 a second, each canvas picture
        # a new one. A second of the camera's is one of robot time: on a loaded machine the
        # paced loop itself falls behind the wall clock, and the page is held to what the
        # camera made (the wall rate is in the message).
        count = "return [window.tiltrack.frames, window.tiltrack.frameT, performance.now()]"
        (f0, t0, w0), _ = driver.execute_script(count), time.sleep(2.0)
        f1, t1, w1 = driver.execute_script(count)
        assert t1 - t0 > 0.5, (t0, t1)  # the loop went on
        rate = (f1 - f0) / (t1 - t0)
        assert rate >= 25.0, (rate, (f1 - f0) / ((w1 - w0) / 1000.0))
        pictures = []
        for _ in range(4):
            pictures.append(_canvas_digest(driver, "camera"))
            time.sleep(0.15)
        assert len(set(pictures)) == 4

        # The plots and the state follow the loop.
        draws, errors = driver.execute_script("return window.tiltrack.plotDraws"), \
            _canvas_digest(driver, "plot-errors")
        time.sleep(0.5)
        assert driver.execute_script("return window.tiltrack.plotDraws") >= draws + 3
        assert _canvas_digest(driver, "plot-errors") != errors
        assert _canvas_digest(driver, "plot-si") != _canvas_digest(driver, "plot-modes")
        shown = driver.find_element("id", "state").text
        assert "SI [px]" in shown and "target velocity [m/s]" in shown
        assert driver.find_element("id", "mode").text.startswith("tracking")

        # A click on the ball sets the blob detector's colour from its pixels; one on the grey
        # floor of the frame's top-left corner is refused and says why.
        from selenium.webdriver.common.action_chains import ActionChains

        canvas = driver.find_element("id", "camera")
        scale = canvas.size["width"] / scenario.camera.image_width

        def click(u: float, v: float) -> None:
            ActionChains(driver).move_to_element_with_offset(
                canvas, round((u - canvas.size["width"] / scale / 2) * scale),
                round((v - canvas.size["height"] / scale / 2) * scale)).click().perform()

        x, y, _ = c.steps[-1][3]
        before = c.camera.detector
        click(scenario.camera.cx + x, scenario.camera.cy - y)
        assert _reply_after(driver, 1) == {"type": "done"}
        assert c.camera.detector is not before and isinstance(c.camera.detector, BlobDetector)
        click(3, 3)
        assert _reply_after(driver, 2)["reason"].startswith("aim: the 21 px square about (")
        time.sleep(0.5)
        assert not np.isnan(c.steps[-1][3][0])  # the new colour still finds the ball
        shot = Path(os.environ.get("TILTRACK_SCREENSHOT", tmp_path / "console.png"))
        driver.save_screenshot(str(shot))
        assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_emergency_stop_zeroes_the_commands_within_100_ms_latched_one_operator(
        extras: None) -> None:
    scenario = with_simulation(load_builtin("static"), duration=12.0)
    with console(scenario) as c, chromium() as driver:
        open_console(driver, c.url, TOKEN)
        wait_for(driver, "return window.tiltrack.states > 3")
        operator_tab = driver.current_window_handle
        driver.switch_to.new_window("tab")  # a second page views only
        open_console(driver, c.url, TOKEN)
        wait_for(driver, "return document.getElementById('role').textContent === 'viewer'")
        driver.find_element("id", "pause").click()
        assert _reply_after(driver, 1)["reason"] == "viewer: another client operates"
        assert not c.hub.operator.stopped and not c.hub.operator.paused
        driver.close()
        driver.switch_to.window(operator_tab)

        while not c.steps or c.steps[-1][1] < 1.5:
            time.sleep(0.05)
        assert any(abs(v) > 0 for step in c.steps for v in step[2])  # the robot moves
        clicked = time.time()
        driver.find_element("id", "stop").click()
        assert _reply_after(driver, 1) == {"type": "done"}
        time.sleep(1.5)  # latched: no resume for 1.5 s
        after = [step for step in c.steps if step[0] > clicked]
        zero = [all(v == 0.0 for v in step[2]) for step in after]
        first_zero = after[zero.index(True)][0]
        sent = driver.execute_script("return window.tiltrack.sent")[-1]
        assert sent["type"] == "stop" and clicked <= sent["at"] / 1000.0 + 0.005
        assert first_zero - sent["at"] / 1000.0 <= 0.1, first_zero - sent["at"] / 1000.0
        assert all(zero[zero.index(True):])
        assert "STOPPED" in driver.find_element("id", "mode").text
        resumed = time.time()
        driver.find_element("id", "resume").click()
        assert _reply_after(driver, 2) == {"type": "done"}
        time.sleep(0.5)
        assert any(abs(v) > 0 for s in c.steps if s[0] > resumed for v in s[2])


def test_a_desired_feature_set_on_the_page_reaches_the_controller(extras: None) -> None:
    # The commands of the run with the page's change equal, bit for bit, those of the same run
    # with the change applied before the same step without a console (and differ from those
    # without the change).
    from selenium.webdriver.common.by import By

    from tiltrack.console.operator import ConsoleOperator
    from tiltrack.sim.loop import run_loop

    scenario = with_simulation(load_builtin("static"), duration=5.0)
    with console(scenario) as c, chromium() as driver:
        open_console(driver, c.url, TOKEN)
        wait_for(driver, "return document.getElementById('desired-2').value !== ''")
        while c.steps[-1][1] < 1.0:
            time.sleep(0.05)
        for i, value in enumerate(("12.5", "-8", "42")):
            box = driver.find_element(By.ID, f"desired-{i}")
            box.clear()
            box.send_keys(value)
        driver.find_element(By.ID, "set-desired").click()
        assert _reply_after(driver, 1) == {"type": "done"}
        wait_for(driver, "return document.getElementById('state').textContent !== ''")
        while len(c.trace) == 0:
            time.sleep(0.1)
    applied = [a for a in c.hub.operator.log if a.command.kind == "set"]
    assert len(applied) == 1 and applied[0].refused is None
    assert applied[0].command.parameters == {"desired": [12.5, -8, 42]}
    assert c.hub.operator.scenario.controller.desired == (12.5, -8.0, 42.0)

    class Scripted(ConsoleOperator):
        def step(self, *args: Any) -> Any:
            if self._steps == applied[0].before_step:
                self.apply(applied[0].command)
            return super().step(*args)

    replay, _ = run_loop([scenario], 1, controller=Scripted(scenario))
    unchanged, _ = run_loop([scenario], 1)
    np.testing.assert_array_equal(c.trace[0][0], replay[0])
    k = applied[0].before_step
    assert 20 < k < len(replay[0]) - 20
    np.testing.assert_array_equal(c.trace[0][0][:k], unchanged[0][:k])
    assert not np.array_equal(c.trace[0][0][k + 1:], unchanged[0][k + 1:], equal_nan=True)


def test_a_foreign_host_is_refused_in_the_browser(extras: None) -> None:
    # DNS rebinding: a stranger's name resolved to this machine. The page, and so its
    # WebSocket, never load under that name; under the console's own name they do.
    scenario = with_simulation(load_builtin("static"), duration=30.0)
    with console(scenario) as c, chromium(
            "--host-resolver-rules=MAP attacker.example 127.0.0.1",
            "--proxy-bypass-list=attacker.example") as driver:
        port = c.address.rsplit(":", 1)[1]
        driver.get(f"http://attacker.example:{port}/")
        assert "host not allowed" in driver.find_element("tag name", "body").text
        assert driver.execute_script("return window.tiltrack === undefined")
        assert c.hub.operator.stopped is False
        open_console(driver, f"http://localhost:{port}/", TOKEN)
        wait_for(driver, "return window.tiltrack.states > 2")


def test_the_credential_reaches_neither_another_port_nor_the_browser_s_profile(
        extras: None, tmp_path: Path) -> None:
    # Another web service on the robot's address: the page's token must never reach it (a
    # cookie would: cookies are not scoped by port). Nor is it in any file of the browser's
    # profile once it has quit (history, sessions, top sites, caches: an address with the
    # token in it, fragment or query, would be kept there).
    import http.server

    seen: list[str] = []

    class Recording(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            seen.append(f"{self.path}\n{self.headers}")
            self.send_response(200)
            self.end_headers()
            self.wfile.write(b"elsewhere")

        def log_message(self, *args: Any) -> None:
            pass

    other = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Recording)
    threading.Thread(target=other.serve_forever, daemon=True).start()
    scenario = with_simulation(load_builtin("static"), duration=30.0)
    profile = tmp_path / "profile"
    try:
        with console(scenario) as c, chromium(f"--user-data-dir={profile}") as driver:
            # A token in the address is not used, and the page says so.
            driver.get(f"{c.url}#token=put-in-the-address")
            wait_for(driver, "return !document.getElementById('sign-in').hidden")
            assert "not used" in driver.find_element("id", "sign-in-note").text
            open_console(driver, c.url, TOKEN)
            wait_for(driver, "return window.tiltrack.states > 2")
            assert driver.find_element("id", "role").text == "operator"
            driver.refresh()  # a reload asks again: the token was in the page's memory only
            wait_for(driver, "return !document.getElementById('sign-in').hidden")
            open_console(driver, c.url, TOKEN)
            wait_for(driver, "return window.tiltrack.states > 2")
            driver.get(f"http://127.0.0.1:{other.server_address[1]}/anything")
            assert "elsewhere" in driver.find_element("tag name", "body").text
    finally:
        other.shutdown()
        other.server_close()
    assert seen and all(TOKEN not in request for request in seen), seen
    files = [path for path in profile.rglob("*") if path.is_file()]
    assert any(path.name == "History" for path in files)  # the profile was written
    kept = [path for path in files if TOKEN.encode() in path.read_bytes()
            or TOKEN.encode("utf-16-le") in path.read_bytes()]
    assert kept == []
