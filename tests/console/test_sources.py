"""The console over TLS, and `tiltrack live --console`: a live run on a video file whose robot
a WebSocket client stops."""

import datetime
import json
import ssl
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.conftest import require_extra, with_simulation
from tiltrack.scenario import load_builtin

TOKEN = "a-token-of-twenty-four-c"


@pytest.fixture(scope="module")
def extras() -> None:
    for module in ("starlette", "uvicorn", "websockets", "cryptography"):
        require_extra(module)


def _self_signed(folder: Path) -> tuple[Path, Path]:
    """A certificate for 127.0.0.1 and its key, as PEM files."""
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "tiltrack test")])
    now = datetime.datetime.now(datetime.UTC)
    certificate = (x509.CertificateBuilder().subject_name(name).issuer_name(name)
                   .public_key(key.public_key()).serial_number(x509.random_serial_number())
                   .not_valid_before(now - datetime.timedelta(days=1))
                   .not_valid_after(now + datetime.timedelta(days=2))
                   .add_extension(x509.SubjectAlternativeName(
                       [x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]), critical=False)
                   .sign(key, hashes.SHA256()))
    cert, pem_key = folder / "console.crt", folder / "console.key"
    cert.write_bytes(certificate.public_bytes(serialization.Encoding.PEM))
    pem_key.write_bytes(key.private_bytes(serialization.Encoding.PEM,
                                          serialization.PrivateFormat.PKCS8,
                                          serialization.NoEncryption()))
    return cert, pem_key


def test_the_console_serves_https_and_wss_and_refuses_an_http_origin(extras: None,
                                                                       tmp_path: Path) -> None:
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    from tiltrack.console.operator import ConsoleOperator
    from tiltrack.console.server import ConsoleHub, serve

    cert, key = _self_signed(tmp_path)
    hub = ConsoleHub(ConsoleOperator(load_builtin("static")), TOKEN)
    served = serve(hub, certfile=cert, keyfile=key)
    try:
        assert served.url.startswith("https://127.0.0.1:")
        trusted = ssl.create_default_context(cafile=str(cert))
        with urllib.request.urlopen(served.url, context=trusted, timeout=10) as answer:
            assert answer.status == 200 and answer.headers.get("Set-Cookie") is None
        with pytest.raises(urllib.error.URLError):  # a client that does not trust it
            urllib.request.urlopen(f"{served.url}?token={TOKEN}", timeout=10)
        with pytest.raises((urllib.error.URLError, ConnectionError)):  # plain http: no page
            urllib.request.urlopen(f"http://{served.address}/?token={TOKEN}", timeout=10)
        # A page served over plain http (another server on this name) is another origin.
        with pytest.raises(InvalidStatus):
            with connect(f"wss://{served.address}/ws?role=operator&token={TOKEN}",
                         ssl=trusted, open_timeout=10,
                         origin=f"http://{served.address}") as ws:  # type: ignore[arg-type]
                ws.recv(timeout=10)
        with connect(f"wss://{served.address}/ws?role=operator&token={TOKEN}", ssl=trusted,
                     open_timeout=10, origin=f"https://{served.address}") as ws:  # type: ignore[arg-type]
            assert json.loads(ws.recv(timeout=10)) == {"type": "hello", "role": "operator"}
            ws.send('{"type": "stop"}')
            while json.loads(ws.recv(timeout=10))["type"] == "state":
                pass
        assert hub.operator.stopped
    finally:
        served.stop()


def test_a_tls_handshake_that_never_ends_is_closed_within_its_timeout(
        extras: None, tmp_path: Path) -> None:
    # Connections that send nothing, or a TLS record's header and no more, hold the console's
    # sockets only for the handshake timeout (asyncio's default would be 60 s).
    import socket
    import time

    from tiltrack.console.operator import ConsoleOperator
    from tiltrack.console.server import ConsoleHub, serve
    from tiltrack.console.transport import TLS_HANDSHAKE_TIMEOUT_S

    cert, key = _self_signed(tmp_path)
    served = serve(ConsoleHub(ConsoleOperator(load_builtin("static")), TOKEN), certfile=cert,
                   keyfile=key)
    port = int(served.address.rsplit(":", 1)[1])
    try:
        stalled = [socket.create_connection(("127.0.0.1", port), timeout=30) for _ in range(8)]
        start = time.monotonic()
        for s in stalled[::2]:
            s.sendall(b"\x16\x03\x01\x02\x00")  # a handshake record of 512 bytes, never sent
        ended: dict[int, float] = {}
        for k, s in enumerate(stalled):
            s.settimeout(TLS_HANDSHAKE_TIMEOUT_S + 10)
            try:
                while s.recv(4096):
                    pass
            except OSError:
                pass
            ended[k] = time.monotonic() - start
            s.close()
        assert max(ended.values()) <= TLS_HANDSHAKE_TIMEOUT_S + 2.5, ended
        assert min(ended.values()) >= TLS_HANDSHAKE_TIMEOUT_S - 0.5, ended
        trusted = ssl.create_default_context(cafile=str(cert))
        with urllib.request.urlopen(served.url, context=trusted, timeout=10) as answer:
            assert answer.status == 200  # and the console still serves
    finally:
        served.stop()


@pytest.mark.parametrize("flags, reason", [
    (["--certfile", "{cert}"], "--certfile: TLS needs --certfile and --keyfile together"),
    (["--certfile", "{key}", "--keyfile", "{key}"], "do not load as a PEM certificate"),
    (["--certfile", "{cert}", "--keyfile", "{missing}"], "--keyfile: "),
])
def test_bad_tls_files_get_a_one_line_error(extras: None, tmp_path: Path, flags: list[str],
                                           reason: str) -> None:
    cert, key = _self_signed(tmp_path)
    given = [f.format(cert=cert, key=key, missing=tmp_path / "none.key") for f in flags]
    done = subprocess.run([sys.executable, "-m", "tiltrack.cli", "run", "static", "--out",
                           str(tmp_path / "out"), "--console", "--port", "0", *given],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and reason in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert not (tmp_path / "out").exists()


def test_tiltrack_live_console_stops_the_live_robot(extras: None, tmp_path: Path) -> None:
    # A raw video of a blob run, replayed by `tiltrack live --console` at its frame rate: the
    # page's frames come, and a stop sent at t >= 1.5 s zeroes the commands from then on.
    require_extra("cv2")
    from websockets.sync.client import connect

    from tiltrack.cli import _with_vision
    from tiltrack.console.server import FRAME_HEADER
    from tiltrack.sim import simulate
    from tiltrack.vision.camera import RenderedCamera, camera_seed
    from tiltrack.vision.video import VideoSink

    scenario = with_simulation(_with_vision(load_builtin("straight"), "blob"), duration=4.0)
    raw = VideoSink(scenario, tmp_path / "camera.avi", raw=True)
    simulate(scenario, camera=RenderedCamera(scenario, camera_seed(scenario, 0), raw))
    raw.close()
    out = tmp_path / "live"
    with subprocess.Popen([sys.executable, "-m", "tiltrack.cli", "live", "--source",
                           str(tmp_path / "camera.avi"), "--detector", "blob", "--scenario",
                           "straight", "--out", str(out), "--quiet", "--console", "--port", "0"],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) as process:
        try:
            line = process.stdout.readline()  # type: ignore[union-attr]
            assert line.startswith("console: http://127.0.0.1:"), line
            address = line.split("//")[1].split("/")[0]
            frames: list[bytes] = []
            with connect(f"ws://{address}/ws?role=operator", open_timeout=10,
                         max_size=2**22) as ws:
                seen = 0.0
                while seen < 1.5:
                    message: Any = ws.recv(timeout=30)
                    if isinstance(message, bytes):
                        frames.append(message)
                    elif json.loads(message)["type"] == "state":
                        seen = json.loads(message)["state"].get("t", 0.0)
                ws.send('{"type": "stop"}')
                while (reply := ws.recv(timeout=10)) and (
                        isinstance(reply, bytes) or json.loads(reply)["type"] == "state"):
                    pass
                assert json.loads(reply) == {"type": "done"}
            _, err = process.communicate(timeout=60)
            assert process.returncode == 0, err
        finally:
            process.kill()
    assert len(frames) >= 30  # the live frames, annotated, 1.5 s at 30 fps
    stamps = [FRAME_HEADER.unpack(f[:FRAME_HEADER.size])[1] for f in frames]
    assert stamps == sorted(stamps)
    commands = np.genfromtxt(out / "commands.csv", delimiter=",", names=True)
    moving = np.abs(commands["v"]) + np.abs(commands["w"]) + np.abs(commands["w_t"]) > 0
    assert np.any(moving[commands["t"] < 1.5])
    stopped = np.flatnonzero(~moving & (commands["t"] > seen))
    assert stopped.size and commands["t"][stopped[0]] - seen < 0.5
    assert not np.any(moving[commands["t"] >= commands["t"][stopped[0]]])  # latched


@pytest.mark.parametrize("cpus, reason", [
    ("last", "--console-cpus: must be 'auto', 'none' or CPU numbers; got 'last'"),
    ("4096", "--console-cpus: must be some of this process's CPUs"),
])
def test_console_cpus_that_cannot_be_had_get_a_one_line_error(extras: None, tmp_path: Path,
                                                              cpus: str, reason: str) -> None:
    done = subprocess.run([sys.executable, "-m", "tiltrack.cli", "run", "static", "--out",
                           str(tmp_path / "out"), "--console", "--port", "0", "--console-cpus",
                           cpus], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and reason in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert not (tmp_path / "out").exists()
