"""Talk (two-way audio over WebRTC, aiortc) between the page in a headless Chromium and the
robot's side: Chromium's fake microphone plays an 880 Hz tone, which the robot records; the
robot plays a 440 Hz file, which the page hears (its level measured by WebRTC's statistics).
ICE stays on loopback: aioice leaves 127.0.0.1 out of its host candidates, so the test gives
it that address alone, and Chromium is allowed loopback candidates."""

import json
import time
import wave
from pathlib import Path

import numpy as np
import pytest

from tests.browser import chromium, open_console, wait_for
from tests.conftest import require_extra
from tiltrack.scenario import load_builtin

TOKEN = "a-token-of-twenty-four-c"
RATE = 48_000


@pytest.fixture
def loopback_ice(monkeypatch: pytest.MonkeyPatch) -> None:
    for module in ("starlette", "uvicorn", "websockets", "aiortc", "selenium"):
        require_extra(module)
    import aioice.ice

    monkeypatch.setattr(aioice.ice, "get_host_addresses", lambda use_ipv4, use_ipv6: ["127.0.0.1"])


def _tone(path: Path, hz: float, seconds: float = 10.0) -> Path:
    t = np.arange(int(seconds * RATE)) / RATE
    with wave.open(str(path), "wb") as out:
        out.setnchannels(1)
        out.setsampwidth(2)
        out.setframerate(RATE)
        out.writeframes((0.5 * 32767 * np.sin(2 * np.pi * hz * t)).astype("<i2").tobytes())
    return path


def _read(path: Path) -> tuple[np.ndarray, int]:
    with wave.open(str(path)) as recorded:
        data = np.frombuffer(recorded.readframes(recorded.getnframes()), "<i2")
        return data[::recorded.getnchannels()].astype(float), recorded.getframerate()


def test_the_page_and_the_robot_hear_each_other(loopback_ice: None, tmp_path: Path) -> None:
    from tiltrack.console.operator import ConsoleOperator
    from tiltrack.console.server import ConsoleHub, serve
    from tiltrack.console.talk import RobotTalk, TalkSettings

    recorded = tmp_path / "from_the_page.wav"
    talk = RobotTalk(TalkSettings(str(_tone(tmp_path / "robot.wav", 440.0)), str(recorded)))
    hub = ConsoleHub(ConsoleOperator(load_builtin("static")), TOKEN, talk=talk)
    served = serve(hub)
    microphone = _tone(tmp_path / "microphone.wav", 880.0)
    try:
        with chromium("--use-fake-ui-for-media-stream", "--use-fake-device-for-media-stream",
                      f"--use-file-for-fake-audio-capture={microphone}",
                      "--allow-loopback-in-peer-connection",
                      "--disable-features=WebRtcHideLocalIpsWithMdns") as driver:
            open_console(driver, served.url, TOKEN)
            wait_for(driver, "return document.getElementById('role').textContent === "
                     "'operator'")
            driver.find_element("id", "talk").click()
            wait_for(driver, "return window.tiltrack.talk.state === 'connected'", 30)
            # The robot's tone reaches the page: WebRTC measures its level.
            wait_for(driver, "return window.tiltrack.talk.energy > 0.05", 30)
            level = driver.execute_script("return window.tiltrack.talk.level")
            assert level > 0.05, level
            time.sleep(2.0)
            driver.find_element("id", "hangup").click()
            assert wait_for(driver, "return window.tiltrack.replies[0] || null") == \
                {"type": "done"}
    finally:
        served.stop()
    assert talk.calls == 1
    sound, rate = _read(recorded)  # closed at the hang-up: complete
    assert len(sound) / rate > 1.5
    assert np.sqrt(np.mean(sound ** 2)) > 1000.0  # not silence
    spectrum = np.abs(np.fft.rfft(sound))
    assert abs(np.argmax(spectrum) * rate / len(sound) - 880.0) < 10.0  # the page's tone


def test_a_console_without_sound_refuses_a_call(loopback_ice: None) -> None:
    from websockets.sync.client import connect

    from tiltrack.console.operator import ConsoleOperator
    from tiltrack.console.server import ConsoleHub, serve

    served = serve(ConsoleHub(ConsoleOperator(load_builtin("static")), TOKEN))
    try:
        with connect(f"ws://{served.address}/ws?role=operator&token={TOKEN}",
                     open_timeout=10) as ws:
            ws.send(json.dumps({"type": "talk", "sdp": "v=0\r\n"}))
            while (message := json.loads(ws.recv(timeout=10)))["type"] in ("hello", "state"):
                pass
            assert message == {"type": "refused", "reason": "talk: this console has no sound "
                               "(--talk-play, --talk-record)"}
    finally:
        served.stop()


def test_talk_files_are_checked_at_start(tmp_path: Path) -> None:
    from tiltrack.console.talk import TalkSettings, media_of
    from tiltrack.params import ParameterError

    assert media_of("alsa:default") == ("default", "alsa")
    assert media_of("pulse:x") == ("x", "pulse")
    assert media_of(str(tmp_path / "a.wav")) == (str(tmp_path / "a.wav"), None)
    with pytest.raises(ParameterError, match=r"^--talk-play: '.*none.wav' is not a file"):
        TalkSettings(play=str(tmp_path / "none.wav"))
    with pytest.raises(ParameterError, match=r"^--talk-record: no folder for"):
        TalkSettings(record=str(tmp_path / "no" / "x.wav"))
