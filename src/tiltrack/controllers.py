"""The registry of controller kinds: each name a scenario's ``[controller] kind`` or the
command line's ``--controllers`` may give, the code the compiled step dispatches on, the keys
that are its gains, and what it is.

The scenario's check, the command line's choices, the suite's tuning and the docs read this
table. A new kind is a compiled command in `tiltrack.control.baselines` (the one signature of
`baseline_command`), its gains as ``[controller]`` keys of `tiltrack.params.Controller`, and one
row here; a test holds that every registered code is dispatched, and to a command of its own.
(The compiled step cannot look a function up in a table at run time, so the dispatch is one
branch on the code.) This module sits low in the layers and imports nothing of the project.
"""

from typing import NamedTuple

__all__ = ["CONTROLLERS", "ControllerEntry", "controller_code", "controller_kinds"]


class ControllerEntry(NamedTuple):
    """One registered controller kind."""

    code: int
    """What the compiled step dispatches on (`tiltrack.control.laws.LAW_PARAMS` ``kind``)."""
    gains: tuple[str, ...]
    """Its gains: ``[controller]`` keys, scaled together by the suite's tuning."""
    summary: str
    """What it is, in a few words (the command line's help and the docs)."""


CONTROLLERS: dict[str, ControllerEntry] = {
    "tsai_song": ControllerEntry(0, ("rho",), "eq. 12, the paper's pole-placement law"),
    "ibvs": ControllerEntry(1, ("ibvs_gain",),
                            "image-based visual servoing, u = lambda L^+ (X_f - X), damped near "
                            "the singular set"),
    "pid": ControllerEntry(2, ("pid_kp", "pid_ki", "pid_kd"),
                           "decoupled PID channels on the range and the image errors"),
    "pbvs": ControllerEntry(3, ("pbvs_gain",),
                            "position-based: a pursuit of the reconstructed target to the "
                            "standoff range"),
    "learned": ControllerEntry(4, ("learned_weights",),
                               "a linear policy from the image errors and the target's "
                               "velocity, learned by CMA-ES"),
}
"""The controller kinds by name; the first is the default."""


def controller_kinds() -> tuple[str, ...]:
    """The registered kinds' names, the default first.

    Returns
    -------
    tuple of str
    """
    return tuple(CONTROLLERS)


def controller_code(kind: str) -> int:
    """The code the compiled step dispatches on for a kind.

    Parameters
    ----------
    kind : str
        A registered name.

    Returns
    -------
    int
    """
    return CONTROLLERS[kind].code
