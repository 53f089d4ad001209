"""Ranged numbers on a command line: an argparse type that refuses, in one line, a number out
of its range (the `tiltrack` command's and the soak's options)."""

import argparse
import math
from dataclasses import dataclass

__all__ = ["NumberArgument"]


@dataclass(frozen=True)
class NumberArgument:
    """An argparse type: a number in [lo, hi] (or (lo, hi] with `open_low`), refused in one line
    that names the range.

    Attributes
    ----------
    lo, hi : float
        The range.
    unit : str
        Its unit, for the message.
    integer : bool
        Whole numbers only.
    open_low : bool
        `lo` itself is out.
    """

    lo: float
    hi: float
    unit: str = ""
    integer: bool = False
    open_low: bool = False

    @property
    def allowed(self) -> str:
        """The range as the messages give it: "in (0, 1000] Hz"."""
        unit = f" {self.unit}" if self.unit else ""
        lo, hi = (f"{self.lo}", f"{self.hi}") if self.integer else (f"{self.lo:g}", f"{self.hi:g}")
        return f"in {'(' if self.open_low else '['}{lo}, {hi}]{unit}"

    def __call__(self, text: str) -> float | int:
        """The value of `text`, or `argparse.ArgumentTypeError`."""
        try:
            value: float | int = int(text) if self.integer else float(text)
        except ValueError:
            kind = "an integer" if self.integer else "a number"
            raise argparse.ArgumentTypeError(f"must be {kind} {self.allowed} (got {text!r})"
                                             ) from None
        finite = self.integer or math.isfinite(value)  # (an int may be too large for a float)
        if not (finite and (self.lo < value if self.open_low else self.lo <= value)
                and value <= self.hi):
            raise argparse.ArgumentTypeError(f"must be {self.allowed} (got {text})")
        return value
