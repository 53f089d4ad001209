"""The controller's modes and statuses, as recorded in the trace's `mode` and `status` columns,
and the policy between the modes: a table of transitions (`TRANSITIONS`).

Each step the controller works out which events happened (a detection passed the gate, the
loss rule held, SI fell below its threshold, ...) and asks the table where each one leads from
the mode it is in (`mode_after`); an event with no row for the mode leaves it where it is
(`takes` says whether there is one). What the controller does on entering a mode (keep the last
command for the stop ramp, restart the track, ...) is the step's; which mode follows which is
this table's alone. The site's robustness page shows it, generated from here.
"""

from typing import Any, NamedTuple

from numba.extending import register_jitable

__all__ = ["EVENTS", "EVENT_CLEAR_OF_SINGULAR", "EVENT_CONFIRMED", "EVENT_DETECTION",
           "EVENT_LOSS", "EVENT_LOSS_COASTED", "EVENT_NEAR_SINGULAR", "EVENT_REGAINED",
           "EVENT_STOPPED", "MODE_COASTING", "MODE_FALLBACK", "MODE_LOST", "MODE_NAMES",
           "MODE_SEARCHING", "MODE_TRACKING", "STATUS_OK", "STATUS_STOPPED", "TRANSITIONS",
           "Transition", "mode_after", "takes"]

MODE_TRACKING = 0
"""The law of eq. 12 (with the blend out of the fallback) drives the robot."""
MODE_FALLBACK = 1
"""SI fell below the supervisor's threshold: the PID fallback drives the robot."""
MODE_LOST = 2
"""The target is lost: the commands ramp down to a stop."""
MODE_SEARCHING = 3
"""Stopped after a loss: turning and tilting where the target is expected (`loss.search`)."""
MODE_COASTING = 4
"""No detection for `loss.timeout`, but the estimator's prediction is still trustworthy: the law
runs on the predicted features (between tracking and lost)."""
MODE_NAMES = ("tracking", "fallback", "lost", "searching", "coasting")

STATUS_OK = 0
"""The command was the mode's own (the law's, the fallback's, the ramp's, the search's, or
the last one held while there were no features)."""
STATUS_STOPPED = 1
"""The law's command was not finite or SI was below `min_si`: the robot was stopped."""

(EVENT_DETECTION, EVENT_LOSS_COASTED, EVENT_LOSS, EVENT_REGAINED, EVENT_CONFIRMED,
 EVENT_NEAR_SINGULAR, EVENT_CLEAR_OF_SINGULAR, EVENT_STOPPED) = range(8)
EVENTS = {
    EVENT_DETECTION: "a detection passes the filter's gate",
    EVENT_LOSS_COASTED: "the loss rule holds (no detection accepted for `loss.timeout`, "
                        "`loss.reject_limit` rejections in a row, or the predicted box outside "
                        "the image) while the law drives, and the prediction is trustworthy: a "
                        "confirmed track with fewer than `reject_limit` rejections, within "
                        "`loss.coast_horizon` of the last detection, the predicted box in the "
                        "image, its spread within `loss.coast_spread`",
    EVENT_LOSS: "the loss rule holds, and the prediction is not trustworthy (or the fallback "
                "drives)",
    EVENT_REGAINED: "a detection passes the gate against the prediction kept from the loss, "
                    "within `loss.coast_horizon` of the last detection of a confirmed track",
    EVENT_CONFIRMED: "`loss.confirm_frames` detections in a row",
    EVENT_NEAR_SINGULAR: "the signed SI of eq. 11 falls below `supervisor.si_threshold`, the "
                         "supervisor enabled",
    EVENT_CLEAR_OF_SINGULAR: "the signed SI rises above `supervisor.si_threshold + "
                             "hysteresis`",
    EVENT_STOPPED: "the stop ramp reaches zero, `loss.stop_time` after the loss",
}
"""The events that move the controller between modes, in words (what the step checks)."""


class Transition(NamedTuple):
    """One row of the policy: in mode `source`, `event` leads to mode `target`."""

    source: int
    event: int
    target: int


TRANSITIONS = (
    Transition(MODE_COASTING, EVENT_DETECTION, MODE_TRACKING),
    Transition(MODE_TRACKING, EVENT_LOSS_COASTED, MODE_COASTING),
    Transition(MODE_COASTING, EVENT_LOSS_COASTED, MODE_COASTING),
    Transition(MODE_TRACKING, EVENT_LOSS, MODE_LOST),
    Transition(MODE_FALLBACK, EVENT_LOSS, MODE_LOST),
    Transition(MODE_COASTING, EVENT_LOSS, MODE_LOST),
    Transition(MODE_LOST, EVENT_REGAINED, MODE_TRACKING),
    Transition(MODE_SEARCHING, EVENT_REGAINED, MODE_TRACKING),
    Transition(MODE_LOST, EVENT_CONFIRMED, MODE_TRACKING),
    Transition(MODE_SEARCHING, EVENT_CONFIRMED, MODE_TRACKING),
    Transition(MODE_TRACKING, EVENT_NEAR_SINGULAR, MODE_FALLBACK),
    Transition(MODE_FALLBACK, EVENT_CLEAR_OF_SINGULAR, MODE_TRACKING),
    Transition(MODE_LOST, EVENT_STOPPED, MODE_SEARCHING),
)
"""The mode policy, in the order the step checks the events; at most one row for each mode and
event."""

# The table as the compiled step reads it (numba takes tuples of ints as constants).
_SOURCES = tuple(row.source for row in TRANSITIONS)
_EVENTS = tuple(row.event for row in TRANSITIONS)
_TARGETS = tuple(row.target for row in TRANSITIONS)


@register_jitable
def _row(mode: int, event: int) -> Any:
    for i in range(len(_SOURCES)):
        if _SOURCES[i] == mode and _EVENTS[i] == event:
            return i
    return -1


@register_jitable
def takes(mode: int, event: int) -> Any:
    """Whether `event` leads anywhere from `mode` (a row of `TRANSITIONS`).

    Parameters
    ----------
    mode, event : int
        A mode and an event code.

    Returns
    -------
    bool
    """
    return _row(mode, event) >= 0


@register_jitable
def mode_after(mode: int, event: int) -> Any:
    """The mode `event` leads to from `mode` (`TRANSITIONS`); `mode` itself without a row.

    Parameters
    ----------
    mode, event : int
        A mode and an event code.

    Returns
    -------
    int
    """
    i = _row(mode, event)
    return _TARGETS[i] if i >= 0 else mode
