"""Progress of long commands on a terminal (tqdm), and none when the output is piped."""

import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

from tqdm import tqdm

__all__ = ["progress_bar"]


@contextmanager
def progress_bar(total: int, description: str, unit: str = "step", shown: bool = True,
                 defer_interrupt: bool = False) -> Iterator[Callable[[int], None]]:
    """A bar on standard error while the block runs; shown only when that is a terminal.

    Parameters
    ----------
    total : int
        What 100 % is (steps, frames, studies).
    description : str
        Its label.
    unit : str
        What is counted.
    shown : bool
        False: no bar even on a terminal (a caller's own choice).
    defer_interrupt : bool
        Take Ctrl-C (SIGINT), and a process manager's SIGTERM as the same, at the next
        update instead of wherever the main thread is: the
        `KeyboardInterrupt` then comes from the update, inside the loop that turns it into a
        partial result, and never from a finalizer or a library's handler that would swallow
        it. A second Ctrl-C before that update interrupts at once. Only in the main thread;
        the handler before is restored after the block.

    Yields
    ------
    callable
        Called with the count done so far (as `tiltrack.sim.loop.run_loop`'s `progress`).
    """
    bar = tqdm(total=total, desc=description, unit=unit, file=sys.stderr,
               disable=None if shown else True,
               leave=False, dynamic_ncols=True, mininterval=0.2)
    pending: list[int] = []
    previous: dict[int, Any] = {}
    if defer_interrupt and threading.current_thread() is threading.main_thread():
        def note(signum: int, frame: FrameType | None) -> None:
            if pending:
                raise KeyboardInterrupt
            pending.append(signum)

        # SIGTERM's default ends the process at once and writes nothing.
        previous = {n: signal.signal(n, note) for n in (signal.SIGINT, signal.SIGTERM)}

    def update(done: int) -> None:
        bar.update(done - bar.n)
        if pending:
            raise KeyboardInterrupt

    try:
        yield update
    finally:
        bar.close()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
