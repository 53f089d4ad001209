"""Progress of long commands on a terminal (tqdm), and none when the output is piped."""

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from tqdm import tqdm

__all__ = ["progress_bar"]


@contextmanager
def progress_bar(total: int, description: str, unit: str = "step", shown: bool = True
                 ) -> Iterator[Callable[[int], None]]:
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

    Yields
    ------
    callable
        Called with the count done so far (as `tiltrack.sim.loop.run_loop`'s `progress`).
    """
    bar = tqdm(total=total, desc=description, unit=unit, file=sys.stderr,
               disable=None if shown else True,
               leave=False, dynamic_ncols=True, mininterval=0.2)

    def update(done: int) -> None:
        bar.update(done - bar.n)

    try:
        yield update
    finally:
        bar.close()
