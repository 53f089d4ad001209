"""The controller's modes and statuses, as recorded in the trace's `mode` and `status` columns."""

__all__ = ["MODE_COASTING", "MODE_FALLBACK", "MODE_LOST", "MODE_NAMES", "MODE_SEARCHING",
           "MODE_TRACKING", "STATUS_OK", "STATUS_STOPPED"]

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
