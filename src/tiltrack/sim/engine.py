"""The closed-loop kernel and its Python entry points.

Per trial and control step k (t = k / control_rate): the target's state (closed form), the
features measured from the exact projection (eq. 2), the command of eq. 12 (or a safe stop), the
trace row, then the plant over one control period. Under the zero-order hold the command is
constant over the period, so the robot's arc and the tilt are integrated exactly; in 'continuous'
mode the law is evaluated at every RK4 stage instead. Trials run in parallel (numba prange).
"""

import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numba import prange
from numpy.typing import NDArray

from tiltrack._jit import compiled_kernel
from tiltrack.control import modes, tsai_song
from tiltrack.control.modes import MODE_TRACKING
from tiltrack.control.tsai_song import STATUS_OK, STATUS_STOPPED, tsai_song_law
from tiltrack.model import image_model, kinematics, projection
from tiltrack.model.kinematics import target_state, unicycle_arc, wheels_from_unicycle
from tiltrack.model.projection import camera_coordinates, features_from_camera
from tiltrack.params import Scenario
from tiltrack.sim import layout as L  # noqa: N812 (a short name for the column indices)
from tiltrack.sim.loop import run_loop
from tiltrack.sim.result import BatchResult, RunInterrupted, SimulationResult

__all__ = ["STATUS_BEHIND", "simulate", "simulate_batch"]

STATUS_BEHIND = 2
"""The target was not in front of the camera (z_c <= 0): no features, the robot was stopped."""

_MIN_DEPTH = 1e-6  # [m]: below this depth there is no image of the target

_SOURCES = (projection, image_model, kinematics, tsai_song, L, modes, sys.modules[__name__])
_kernel = compiled_kernel(*_SOURCES)
_parallel_kernel = compiled_kernel(*_SOURCES, parallel=True)


@_kernel
def _step_row(p: NDArray[np.float64], target_start: NDArray[np.float64],
              target_motion: NDArray[np.float64], waypoints: NDArray[np.float64], t: float,
              rz: float, rx: float, th: float, phi: float) -> tuple[float, ...]:
    """One trace row (see `layout.TRACE_COLUMNS`) at time t for robot state (rz, rx, th, phi).

    The target's state, the features from the exact projection (eq. 2), the law of eq. 12, and
    the safe stop where the law's command is not finite, SI is below its threshold or the target
    is not in front of the camera.
    """
    tx, ty, tz, tvx, tvy, tvz = target_state(t, int(p[L.MOTION]), target_start, target_motion,
                                             waypoints)
    x_c, y_c, z_c = camera_coordinates(rz, rx, th, phi, tx, ty, tz, p[L.DY])
    x_i, y_i, d_x = features_from_camera(x_c, y_c, z_c, p[L.FX], p[L.FY], p[L.WIDTH])
    v, w, w_t, det, si = tsai_song_law(
        x_i, y_i, d_x, phi, th, tvx, tvy, tvz,
        p[L.DES_X], p[L.DES_Y], p[L.DES_D], p[L.RATE_X], p[L.RATE_Y], p[L.RATE_D],
        p[L.CTL_FX], p[L.CTL_FY], p[L.CTL_WIDTH], p[L.CTL_DY])
    status = STATUS_OK
    if z_c <= _MIN_DEPTH:
        status = STATUS_BEHIND
    elif not (np.isfinite(v) and np.isfinite(w) and np.isfinite(w_t) and si >= p[L.MIN_SI]):
        status = STATUS_STOPPED
    if status != STATUS_OK:
        v, w, w_t = 0.0, 0.0, 0.0
    wheel_r, wheel_l = wheels_from_unicycle(v, w, p[L.WHEEL_BASE])
    # The ideal loop sees the true velocity and the exact features, and always tracks.
    return (t, rz, rx, th, phi, tx, ty, tz, tvx, tvy, tvz, x_i, y_i, d_x, v, w, w_t, si, det,
            tvx, tvy, tvz, x_i, y_i, d_x, wheel_r, wheel_l, float(status), float(MODE_TRACKING))


@_kernel
def _rk4_period(p: NDArray[np.float64], target_start: NDArray[np.float64],
                target_motion: NDArray[np.float64], waypoints: NDArray[np.float64], t0: float,
                dt: float, substeps: int, rz: float, rx: float, th: float,
                phi: float) -> tuple[float, float, float, float]:
    """Integrate the closed loop over one period with the law evaluated continuously (RK4)."""
    h = dt / substeps
    k = np.zeros((4, 4))  # rates (dz, dx, dtheta, dphi) at the four RK4 stages
    for j in range(substeps):
        t = t0 + j * h
        for stage in range(4):
            step = 0.0 if stage == 0 else (h if stage == 3 else 0.5 * h)
            prev = 0 if stage == 0 else stage - 1
            s_z, s_x = rz + step * k[prev, 0], rx + step * k[prev, 1]
            s_th, s_phi = th + step * k[prev, 2], phi + step * k[prev, 3]
            row = _step_row(p, target_start, target_motion, waypoints, t + step, s_z, s_x, s_th,
                            s_phi)
            v, w, w_t = row[L.COL_V], row[L.COL_W], row[L.COL_W_T]
            k[stage, 0], k[stage, 1] = v * np.cos(s_th), v * np.sin(s_th)
            k[stage, 2], k[stage, 3] = w, w_t
        rz += h / 6.0 * (k[0, 0] + 2.0 * k[1, 0] + 2.0 * k[2, 0] + k[3, 0])
        rx += h / 6.0 * (k[0, 1] + 2.0 * k[1, 1] + 2.0 * k[2, 1] + k[3, 1])
        th += h / 6.0 * (k[0, 2] + 2.0 * k[1, 2] + 2.0 * k[2, 2] + k[3, 2])
        phi += h / 6.0 * (k[0, 3] + 2.0 * k[1, 3] + 2.0 * k[2, 3] + k[3, 3])
    return rz, rx, th, phi


@_kernel
def _run_trial(p: NDArray[np.float64], waypoints: NDArray[np.float64], n_steps: int, dt: float,
               substeps: int, continuous: bool, stride: int, trace: NDArray[np.float64],
               summary: NDArray[np.float64]) -> None:
    """One trial: n_steps control periods; every `stride`-th row goes to `trace`."""
    target_start = p[L.TARGET_START:L.TARGET_START + 4]
    target_motion = p[L.TARGET_MOTION:L.TARGET_MOTION + 5]
    rz, rx, th, phi = p[L.ROBOT_Z], p[L.ROBOT_X], p[L.ROBOT_THETA], p[L.TILT]
    min_si = np.inf
    stopped = 0
    n_rec = trace.shape[0]
    row = _step_row(p, target_start, target_motion, waypoints, 0.0, rz, rx, th, phi)  # types `row`
    for k in range(n_steps):
        t = k * dt
        row = _step_row(p, target_start, target_motion, waypoints, t, rz, rx, th, phi)
        min_si = min(min_si, row[L.COL_SI])
        if row[L.COL_STATUS] != STATUS_OK:
            stopped += 1
        if k % stride == 0 and k // stride < n_rec:
            for j in range(len(row)):
                trace[k // stride, j] = row[j]
        if continuous:
            rz, rx, th, phi = _rk4_period(p, target_start, target_motion, waypoints, t, dt,
                                          substeps, rz, rx, th, phi)
        else:
            rz, rx, th = unicycle_arc(rz, rx, th, row[L.COL_V], row[L.COL_W], dt)
            phi = min(max(phi + row[L.COL_W_T] * dt, p[L.TILT_MIN]), p[L.TILT_MAX])
    summary[0] = p[L.DES_X] - row[L.COL_X_I]
    summary[1] = p[L.DES_Y] - row[L.COL_Y_I]
    summary[2] = p[L.DES_D] - row[L.COL_D_X]
    summary[3] = min_si
    summary[4] = stopped
    summary[5], summary[6], summary[7] = row[L.COL_V], row[L.COL_W], row[L.COL_W_T]


@_parallel_kernel
def _run_batch(params: NDArray[np.float64], waypoints: NDArray[np.float64], n_steps: int,
               dt: float, substeps: int, continuous: bool, stride: int,
               traces: NDArray[np.float64], summary: NDArray[np.float64]) -> None:
    for i in prange(params.shape[0]):
        _run_trial(params[i], waypoints, n_steps, dt, substeps, continuous, stride, traces[i],
                   summary[i])


def simulate_batch(scenarios: Sequence[Scenario], record_stride: int | None = 1,
                   cameras: Mapping[int, Any] | None = None,
                   progress: Callable[[int], None] | None = None) -> BatchResult:
    """Simulate many trials of the same simulation settings.

    Ideal trials (`Scenario.is_ideal`: the paper's assumptions) run in the compiled kernel, in
    parallel; a batch with any other trial runs through the full loop (`tiltrack.sim.loop`).

    Parameters
    ----------
    scenarios : sequence of Scenario
        One per trial; they share `simulation` and (for waypoints) the target's path.
    record_stride : int or None
        Keep every `record_stride`-th trace row; None keeps no trace (summaries only).
    cameras : mapping of trial index to camera, optional
        Cameras for the loop through pixels (see `tiltrack.sim.loop.run_loop`).
    progress : callable, optional
        Called with the steps done after each step of the full loop (the compiled kernel
        reports nothing: it is done in well under a second).

    Returns
    -------
    BatchResult

    Raises
    ------
    RunInterrupted
        On Ctrl-C in the full loop; its `partial` is the `BatchResult` of the steps done.
    """
    stride = 1 if record_stride is None else int(record_stride)
    if stride < 1:
        raise ValueError(f"record_stride: must be >= 1 or None (got {record_stride!r})")
    if cameras or not all(s.is_ideal for s in scenarios):
        try:
            traces, summary = run_loop(scenarios, record_stride, cameras, progress=progress)
        except RunInterrupted as stop:
            traces, summary = stop.partial
            raise stop.carrying(BatchResult(tuple(scenarios), traces, summary, stride)) from None
        return BatchResult(tuple(scenarios), traces, summary, stride)
    params, waypoints = L.pack_batch(scenarios)
    sim = scenarios[0].simulation
    n = params.shape[0]
    n_rec = 0 if record_stride is None else -(-sim.n_steps // stride)
    traces = np.zeros((n, n_rec, len(L.TRACE_COLUMNS)))
    summary = np.zeros((n, len(L.SUMMARY_COLUMNS)))
    _run_batch(params, waypoints, sim.n_steps, sim.dt, sim.substeps, sim.hold == "continuous",
               stride, traces, summary)
    return BatchResult(tuple(scenarios), traces, summary, stride)


def simulate(scenario: Scenario, camera: Any = None,
             progress: Callable[[int], None] | None = None) -> SimulationResult:
    """Simulate one scenario; the same kernel as `simulate_batch`, with one trial.

    Parameters
    ----------
    scenario : Scenario
        The experiment.
    camera : object, optional
        A camera of `tiltrack.vision.camera` to see through instead of the default.
    progress : callable, optional
        See `simulate_batch`.

    Returns
    -------
    SimulationResult
        The full trace (one row per control step).

    Raises
    ------
    RunInterrupted
        On Ctrl-C; its `partial` is the `SimulationResult` of the steps done.
    """
    try:
        return simulate_batch([scenario], cameras=None if camera is None else {0: camera},
                              progress=progress).trial(0)
    except RunInterrupted as stop:
        raise stop.carrying(stop.partial.trial(0)) from None
