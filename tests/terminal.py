"""A command on a pseudo-terminal, as a person runs it: read what it shows, send it Ctrl-C."""

import fcntl
import os
import pty
import re
import select
import signal
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path


class Terminal:
    """`tiltrack ARGS` with its standard output and error on a pseudo-terminal."""

    def __init__(self, args: list[str], cwd: Path, env: dict[str, str] | None = None) -> None:
        master, slave = pty.openpty()
        # A terminal of 30 rows and 100 columns (a bare pty has none, and a bar no room).
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 100, 0, 0))
        self._master = master
        # A process group of its own, as a shell gives a command: Ctrl-C reaches all of it.
        self.process = subprocess.Popen([sys.executable, "-m", "tiltrack.cli", *args], cwd=cwd,
                                        stdin=slave, stdout=slave, stderr=slave,
                                        env=env if env is not None else os.environ.copy(),
                                        start_new_session=True)
        os.close(slave)
        self.shown = b""

    def _read(self, timeout: float) -> None:
        ready, _, _ = select.select([self._master], [], [], timeout)
        if ready:
            try:
                self.shown += os.read(self._master, 65536)
            except OSError:  # the command ended and closed the terminal
                time.sleep(timeout)

    def wait_for(self, text: bytes, timeout: float) -> None:
        """Read until the regular expression `text` matches what is shown (or fail)."""
        end = time.monotonic() + timeout
        while not re.search(text, self.shown):
            if time.monotonic() > end or self.process.poll() is not None:
                self._read(0.1)
                if re.search(text, self.shown):
                    return
                raise AssertionError(f"{text!r} not shown (exit {self.process.poll()}): "
                                     f"{self.shown!r}")
            self._read(0.05)

    def interrupt(self) -> None:
        """Ctrl-C: SIGINT, as the terminal sends it, to the command's whole process group (the
        processes it started too)."""
        os.killpg(self.process.pid, signal.SIGINT)

    def finish(self, timeout: float) -> int:
        """Wait for the command to end, reading all it shows; its exit status."""
        end = time.monotonic() + timeout
        while self.process.poll() is None and time.monotonic() < end:
            self._read(0.05)
        self._read(0.1)
        status = self.process.wait(max(end - time.monotonic(), 1.0))
        os.close(self._master)
        return status
