"""The trial metrics from a whole trace, with numpy: the oracle of `tiltrack.sim.tally`, which
the compiled loop tallies step by step (the definitions in its docstring)."""

import numpy as np

from tiltrack.control.modes import MODE_FALLBACK, MODE_LOST, MODE_SEARCHING, MODE_TRACKING
from tiltrack.experiments.metrics import in_view, settling_time
from tiltrack.sim.result import SimulationResult
from tiltrack.sim.tally import CONVERGED_PX, LOST_PX, TAIL_S


def trial_metrics(r: SimulationResult) -> dict[str, float]:
    """Every column of `tiltrack.sim.layout.METRIC_COLUMNS` from a trace of stride 1."""
    t, dt = r["t"], r.scenario.simulation.dt
    seen = in_view(r)
    magnitude = np.linalg.norm(r.errors, axis=1)
    late = (t >= t[-1] / 2) & seen
    mode = r["mode"].astype(int)
    settle = [settling_time(t, np.where(seen, r.errors[:, i], np.nan)) for i in range(3)]
    final = slice(-round(1.0 / dt), None)  # the last second
    failed = not (np.all(seen[final])
                  and np.all(np.isin(mode[final], (MODE_TRACKING, MODE_FALLBACK))))
    tail = t >= t[-1] - TAIL_S
    errors = np.abs(r.errors[tail])
    offset = float(np.max(errors)) if np.all(np.isfinite(errors)) else np.inf
    lost = not np.all(mode[tail] == MODE_TRACKING) or offset > LOST_PX
    return {
        "rms_error_px": float(np.sqrt(np.mean(magnitude[late] ** 2))) if late.any() else np.nan,
        "max_error_px": float(np.max(magnitude[late])) if late.any() else np.nan,
        "in_view": float(np.mean(seen)),
        "losses": float(np.count_nonzero((mode[1:] == MODE_LOST) & (mode[:-1] != MODE_LOST))),
        "time_lost_s": float(np.count_nonzero((mode == MODE_LOST) | (mode == MODE_SEARCHING))
                             * dt),
        "settling_time_s": np.nan if None in settle else float(max(settle)),
        "effort_v_m": float(np.sum(np.abs(r["v"])) * dt),
        "effort_w_rad": float(np.sum(np.abs(r["w"])) * dt),
        "effort_wt_rad": float(np.sum(np.abs(r["w_t"])) * dt),
        "max_wheel_speed": float(np.max(np.abs(np.concatenate([r["wheel_r"], r["wheel_l"]])))),
        "failed": float(failed or not np.all(np.isfinite(r.commands))),
        "tail_offset_px": offset,
        "converged": float(not lost and offset < CONVERGED_PX),
        "lost": float(lost),
    }
