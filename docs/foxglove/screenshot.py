"""The layout's screenshot: a recording opened in a Foxglove-family web app with the layout,
headless, at one time of the run.

    python docs/foxglove/screenshot.py WEB_BUILD RECORDING OUT.png [--seconds T] [--wait S]

WEB_BUILD is a built web app whose index.html takes a default layout in place of
``/*LICHTBLICK_SUITE_DEFAULT_LAYOUT_PLACEHOLDER*/``: Lichtblick's (the open-source fork of
Foxglove Studio), from its `web:build` target. The folder is copied, the layout
(`tiltrack-layout.json`, beside this file) put into its index.html, and the copy served on
loopback with the recording; Chromium (Selenium, as the console's tests drive it) opens the
recording as a remote file at time T and saves the window after S seconds. Not part of the
tests: no such build is installed by the project.
"""

import argparse
import http.server
import json
import shutil
import socketserver
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

PLACEHOLDER = "/*LICHTBLICK_SUITE_DEFAULT_LAYOUT_PLACEHOLDER*/"
LAYOUT = Path(__file__).with_name("tiltrack-layout.json")


def _ranged_handler(root: Path) -> type[http.server.SimpleHTTPRequestHandler]:
    """Static files with single byte ranges: the remote-file source reads an MCAP by ranges."""

    class Ranged(http.server.SimpleHTTPRequestHandler):
        remaining: int | None = None

        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, directory=str(root), **kwargs)

        def send_head(self) -> Any:
            wanted, path = self.headers.get("Range"), Path(self.translate_path(self.path))
            if wanted is None or not path.is_file():
                return super().send_head()
            size = path.stat().st_size
            first, _, last = wanted.removeprefix("bytes=").partition("-")
            start = int(first) if first else size - int(last)
            end = min(int(last) if last and first else size - 1, size - 1)
            stream = path.open("rb")
            stream.seek(start)
            self.send_response(206)
            self.send_header("Content-Type", "application/octet-stream")
            self.send_header("Content-Range", f"bytes {start}-{end}/{size}")
            self.send_header("Content-Length", str(end - start + 1))
            self.end_headers()
            self.remaining = end - start + 1
            return stream

        def copyfile(self, source: Any, outputfile: Any) -> None:
            if self.remaining is None:
                super().copyfile(source, outputfile)
                return
            while self.remaining > 0 and (chunk := source.read(min(self.remaining, 1 << 16))):
                outputfile.write(chunk)
                self.remaining -= len(chunk)

        def end_headers(self) -> None:
            self.send_header("Accept-Ranges", "bytes")
            super().end_headers()

        def log_message(self, *args: Any) -> None:
            pass

    return Ranged


class _Server(socketserver.ThreadingTCPServer):
    daemon_threads = True

    def handle_error(self, request: Any, client_address: Any) -> None:
        pass  # the app drops range reads it no longer needs: a reset connection is no fault


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("web_build", type=Path)
    parser.add_argument("recording", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--seconds", type=float, default=30.0, help="the run's time shown")
    parser.add_argument("--wait", type=float, default=45.0, help="seconds to let it load")
    args = parser.parse_args()
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder) / "web"
        shutil.copytree(args.web_build, root)
        shutil.copy(args.recording, root / "run.mcap")
        index = (root / "index.html").read_text()
        assert PLACEHOLDER in index, "not a web build that takes a default layout"
        layout = json.dumps(json.loads(LAYOUT.read_text()))
        (root / "index.html").write_text(index.replace(PLACEHOLDER, layout))
        server = _Server(("127.0.0.1", 0), _ranged_handler(root))
        threading.Thread(target=server.serve_forever, daemon=True).start()
        options = webdriver.ChromeOptions()
        for flag in ("--headless=new", "--window-size=1600,1000", "--no-sandbox",
                     "--use-angle=swiftshader", "--enable-unsafe-swiftshader"):
            options.add_argument(flag)
        driver = webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=options)
        try:
            whole, part = divmod(args.seconds, 1.0)
            stamp = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(whole)) + \
                f".{round(part * 1e9):09d}Z"
            base = f"http://127.0.0.1:{server.server_address[1]}"
            driver.get(f"{base}/?ds=remote-file&ds.url={base}/run.mcap&time={stamp}")
            time.sleep(args.wait)
            driver.save_screenshot(str(args.out))
        finally:
            driver.quit()
            server.shutdown()
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
