"""The tracker, compiled: reconstruction, the constant-velocity and turn-rate filters, gating and
the tentative track, for one trial at a time (numba).

Each delivered detection is mapped back to a world position through the inverse of the
diffeomorphism and the odometry at capture time (eq. 2 inverted), with its covariance carried
through that map's Jacobian; a constant-velocity Kalman filter (and, for targets that drive like
robots, a turn-rate EKF started from it) filters it; a detection whose innovation fails a
chi-square gate is rejected, and a track is tentative for its first `confirm_frames` updates.
Nothing here depends on being told the detector's noise: the assumed pixel noise is estimated
online from the innovations (`adapt_noise`), and after `robust_after` rejections in a row a
detection within the gross gate updates the filter with a Huber weight instead of being
rejected (`track`), so rejections never starve the track while gross outliers stay out.
The math is that of the tests' numpy oracle (`tests/oracle/kalman.py`, `turn_rate.py`), written
as fixed-size loops over preallocated arrays (design notes, sec. 5: 20x faster than small numpy
matrices inside numba); the numpy versions are the tests' oracle.

State and parameters are numpy structured records (`TRACKER_STATE`, `TRACKER_PARAMS`); the
functions here take one record of each (one trial) and a `TRACKER_SCRATCH` work record.
"""

import math
from typing import Any

import numpy as np
from numba.extending import register_jitable

from tiltrack._jit import Record, Vector
from tiltrack.model.kinematics import SERIES_BELOW, arc_turn
from tiltrack.model.projection import MIN_DEPTH, camera_coordinates_rotated, features_from_camera

__all__ = ["TRACKER_PARAMS", "TRACKER_SCRATCH", "TRACKER_STATE", "initial_tracker_state"]

CV = 6  # constant-velocity state: (x, y, z, v_x, v_y, v_z)
CT = 7  # turn-rate state: (x, y, z, v_y, psi, s, omega)

# The noise estimate: a median tracker. Where the assumed noise is right, the squared
# Mahalanobis distance of an innovation is chi-square with 3 degrees of freedom, above its
# median half the time; each innovation moves the log of the assumed variance up or down by a
# step that grows with a run of the same sign (fast from a wrong start, fine once right). A
# median has a 50 % breakdown point: outliers move it by their count, not their size.
CHI2_3_MEDIAN = 2.365973884375338  # scipy.stats.chi2.ppf(0.5, 3)
NOISE_STEP = 0.01        # the log-variance step of a single innovation
NOISE_RUN_MAX = 50.0     # a run of the same sign multiplies it up to this
# The estimate never goes below the configured noise: a filter that assumes more noise than
# there is only smooths more, while detections' errors are seldom white (a box rounded to
# whole pixels errs alike for many frames), and trusting them more tracks that error.
NOISE_CEILING_PX = 100.0  # nor above this [px]
# A track restarts where the estimate has risen 4x in variance over the one it started with:
# its covariance and velocity came from too small an R.
NOISE_RESTART = math.log(4.0)

TRACKER_STATE = np.dtype([
    ("kf_x", "f8", (CV,)),     # constant-velocity filter's state
    ("kf_p", "f8", (CV, CV)),  # and covariance
    ("kf_on", "?"),            # it runs
    ("kf_t", "f8"),            # time of its state [s]
    ("kf_since", "f8"),        # when it (re)started [s]
    ("kf_count", "f8"),        # updates since then (a track is tentative below confirm_frames)
    ("ct_x", "f8", (CT,)),     # turn-rate filter's state
    ("ct_p", "f8", (CT, CT)),  # and covariance
    ("ct_on", "?"),            # it runs (its state is kept for the search's aim when it stops)
    ("ct_t", "f8"),            # time of its state [s]
    ("rejections", "f8"),      # gated detections in a row
    ("last_accept", "f8"),     # capture time of the last accepted detection [s]
    ("seen", "f8", (3,)),      # features of the last accepted (or reacquiring) detection [px]
    ("seen_z", "f8", (3,)),    # the last accepted detection, for its world position
    ("seen_pose", "f8", (4,)),  # (`seen_position`): features and capture pose
    ("noise_log", "f8"),       # log of the assumed pixel variance over the configured one
    ("noise_scale", "f8"),     # the assumed pixel noise over the configured one: its exp(1/2)
    ("noise_run", "f8"),       # innovations in a row on the same side of the median (+ above)
    ("noise_at_start", "f8"),  # noise_log when the track started
])
"""What the tracker carries between steps, one record per trial."""

TRACKER_PARAMS = np.dtype([
    ("kalman", "?"),           # a constant-velocity filter runs (estimator kalman or turn_rate)
    ("turn", "?"),             # and a turn-rate filter from it (turn_rate)
    ("accel_std", "f8"),       # white-noise acceleration [m/s^2]
    ("turn_accel_std", "f8"),  # turn-rate acceleration noise [rad/s^2]
    ("turn_rate_std", "f8"),   # the turn-rate filter's prior on omega [rad/s]
    ("turn_warmup", "f8"),     # constant-velocity time before it starts [s]
    ("turn_min_speed", "f8"),  # and the speed it needs [m/s]
    ("meas_px", "f8"),         # pixel noise of a detection [px]
    ("vel_std", "f8"),         # prior velocity standard deviation [m/s]
    ("gate", "f8"),            # largest accepted squared Mahalanobis distance
    ("confirm", "f8"),         # updates a track is tentative for
    ("adaptive", "?"),         # estimate the pixel noise online
    ("robust_after", "f8"),    # rejections in a row before a Huber-weighted update (0: never)
    ("gross_gate", "f8"),      # squared Mahalanobis distance always rejected above
    ("noise_log_max", "f8"),   # noise_log at NOISE_CEILING_PX
])
"""The tracker's settings, one record per trial (`tiltrack.params.Estimator`, `Loss`)."""

TRACKER_SCRATCH = np.dtype([
    ("pos", "f8", (3,)), ("r", "f8", (3, 3)),
    ("x", "f8", (CT,)), ("p", "f8", (CT, CT)),
    ("cx", "f8", (CT,)), ("cp", "f8", (CT, CT)),
    ("tx", "f8", (CT,)), ("tp", "f8", (CT, CT)), ("ux", "f8", (CT,)), ("up", "f8", (CT, CT)),
    ("gain", "f8", (CT, 3)), ("tmp", "f8", (CT, CT)),
])
"""Work arrays of one tracker step (so that a step allocates nothing)."""


def initial_tracker_state(n: int) -> np.ndarray:
    """The tracker before the first detection, for n trials: filters off, identity covariances.

    Parameters
    ----------
    n : int
        Number of trials.

    Returns
    -------
    ndarray of structured records, shape (n,)
    """
    state = np.zeros(n, TRACKER_STATE)
    state["kf_p"] = np.eye(CV)
    state["ct_p"] = np.eye(CT)
    state["seen"][:, 2] = 1.0
    state["noise_scale"] = 1.0
    return state


@register_jitable
def _rotation_of(st: float, ct: float, sp: float, cp: float) -> Any:
    """Rows of R(phi, theta) (`tiltrack.geometry.rotation_world_to_camera`) from the sines and
    cosines of theta and phi."""
    return ct, 0.0, -st, -sp * st, cp, -sp * ct, cp * st, sp, cp * ct


@register_jitable
def _rotation(pose: Vector) -> Any:
    """Rows of R(phi, theta) at a pose (odometry z, x, theta and tilt)."""
    return _rotation_of(math.sin(pose[2]), math.cos(pose[2]), math.sin(pose[3]),
                        math.cos(pose[3]))


@register_jitable
def detection_position(z: Vector, pose: Vector, fx: float, fy: float, width: float,
                       dy: float) -> Any:
    """World position (x, y, z) of the target from its features (eq. 2 inverted).

    X_t = X_m + R(phi, theta)^T (X_c + [0, dy, 0]^T), X_c = (-x_i W / d, y_i z_c / f_y, f_x W /
    d); `pose` is the odometry (z, x, theta) and tilt at capture time.
    """
    return _position_from(z, pose, _rotation(pose), fx, fy, width, dy)


@register_jitable
def _position_from(z: Vector, pose: Vector, rotation: Any, fx: float, fy: float, width: float,
                   dy: float) -> Any:
    """`detection_position` with the pose's rotation (`_rotation`) given."""
    x_i, y_i, d = z[0], z[1], z[2]
    z_c = fx * width / d
    cam0, cam1, cam2 = -x_i * width / d, y_i * z_c / fy + dy, z_c
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation
    return (r00 * cam0 + r10 * cam1 + r20 * cam2 + pose[1],
            r01 * cam0 + r11 * cam1 + r21 * cam2,
            r02 * cam0 + r12 * cam1 + r22 * cam2 + pose[0])


@register_jitable
def reconstruct(z: Vector, pose: Vector, fx: float, fy: float, width: float, dy: float,
                noise_px: float, pos: Vector, cov: Vector) -> Any:
    """`detection_position` into `pos` (3) and its covariance under pixel noise into `cov`.

    R = (R^T J) diag(sigma^2) (R^T J)^T, J = d X_c / d (x_i, y_i, d_x).
    """
    rotation = _rotation(pose)
    pos[0], pos[1], pos[2] = _position_from(z, pose, rotation, fx, fy, width, dy)
    x_i, y_i, d = z[0], z[1], z[2]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation
    j00, j01, j02 = -width / d, 0.0, x_i * width / d**2
    j10, j11, j12 = 0.0, fx * width / (fy * d), -y_i * fx * width / (fy * d**2)
    j20, j21, j22 = 0.0, 0.0, -fx * width / d**2
    # W = R^T J, row by row.
    w00 = r00 * j00 + r10 * j10 + r20 * j20
    w01 = r00 * j01 + r10 * j11 + r20 * j21
    w02 = r00 * j02 + r10 * j12 + r20 * j22
    w10 = r01 * j00 + r11 * j10 + r21 * j20
    w11 = r01 * j01 + r11 * j11 + r21 * j21
    w12 = r01 * j02 + r11 * j12 + r21 * j22
    w20 = r02 * j00 + r12 * j10 + r22 * j20
    w21 = r02 * j01 + r12 * j11 + r22 * j21
    w22 = r02 * j02 + r12 * j12 + r22 * j22
    s2 = noise_px * noise_px
    cov[0, 0] = s2 * (w00 * w00 + w01 * w01 + w02 * w02)
    cov[0, 1] = cov[1, 0] = s2 * (w00 * w10 + w01 * w11 + w02 * w12)
    cov[0, 2] = cov[2, 0] = s2 * (w00 * w20 + w01 * w21 + w02 * w22)
    cov[1, 1] = s2 * (w10 * w10 + w11 * w11 + w12 * w12)
    cov[1, 2] = cov[2, 1] = s2 * (w10 * w20 + w11 * w21 + w12 * w22)
    cov[2, 2] = s2 * (w20 * w20 + w21 * w21 + w22 * w22)


@register_jitable
def cv_predict(x: Vector, p: Vector, dt: float, accel_std: float, out_x: Vector,
               out_p: Vector) -> Any:
    """Constant-velocity prediction over dt >= 0 with white-noise acceleration (F P F^T + Q)."""
    q = accel_std * accel_std
    for i in range(3):
        out_x[i] = x[i] + dt * x[i + 3]
        out_x[i + 3] = x[i + 3]
    # F P, then (F P) F^T; F = [[I, dt I], [0, I]].
    for i in range(CV):
        for j in range(CV):
            out_p[i, j] = p[i, j] + dt * p[i + 3, j] if i < 3 else p[i, j]
    for i in range(CV):
        for j in range(3):
            out_p[i, j] = out_p[i, j] + dt * out_p[i, j + 3]
    q11, q12, q22 = q * dt**3 / 3.0, q * dt**2 / 2.0, q * dt
    for i in range(3):
        out_p[i, i] += q11
        out_p[i, i + 3] += q12
        out_p[i + 3, i] += q12
        out_p[i + 3, i + 3] += q22


# Inlined: its callers pass m as a constant (CV or CT), so the compiler knows the loops' sizes.
@register_jitable(inline="always")
def gated_update(x: Vector, p: Vector, m: int, pos: Vector, r: Vector, scratch: Record,
                 out_x: Vector, out_p: Vector) -> Any:
    """Kalman update of an m-state filter whose first three entries are the position.

    Writes the updated state and covariance (Joseph form) and returns the innovation's squared
    Mahalanobis distance (the caller gates on it and keeps the prediction where it fails).
    """
    gain, tmp = scratch.gain, scratch.tmp
    # S = H P H^T + R and its inverse by cofactors (both symmetric: six entries each).
    s00, s01, s02 = p[0, 0] + r[0, 0], p[0, 1] + r[0, 1], p[0, 2] + r[0, 2]
    s11, s12, s22 = p[1, 1] + r[1, 1], p[1, 2] + r[1, 2], p[2, 2] + r[2, 2]
    c00, c01, c02 = s11 * s22 - s12 * s12, s02 * s12 - s01 * s22, s01 * s12 - s02 * s11
    c11, c12, c22 = s00 * s22 - s02 * s02, s02 * s01 - s00 * s12, s00 * s11 - s01 * s01
    det = s00 * c00 + s01 * c01 + s02 * c02
    i00, i01, i02, i11, i12, i22 = c00 / det, c01 / det, c02 / det, c11 / det, c12 / det, c22 / det
    e0, e1, e2 = pos[0] - x[0], pos[1] - x[1], pos[2] - x[2]
    distance2 = (e0 * (i00 * e0 + i01 * e1 + i02 * e2) + e1 * (i01 * e0 + i11 * e1 + i12 * e2)
                 + e2 * (i02 * e0 + i12 * e1 + i22 * e2))
    for i in range(m):  # K = P H^T S^-1
        p0, p1, p2 = p[i, 0], p[i, 1], p[i, 2]
        g0 = p0 * i00 + p1 * i01 + p2 * i02
        g1 = p0 * i01 + p1 * i11 + p2 * i12
        g2 = p0 * i02 + p1 * i12 + p2 * i22
        gain[i, 0], gain[i, 1], gain[i, 2] = g0, g1, g2
        out_x[i] = x[i] + g0 * e0 + g1 * e1 + g2 * e2
        for j in range(m):  # (I - K H) P
            tmp[i, j] = p[i, j] - (g0 * p[0, j] + g1 * p[1, j] + g2 * p[2, j])
    # Joseph form: (I - K H) P (I - K H)^T + K R K^T keeps P symmetric positive definite; it
    # is symmetric, so its upper triangle is computed and mirrored.
    for i in range(m):
        g0, g1, g2 = gain[i, 0], gain[i, 1], gain[i, 2]
        kr0 = g0 * r[0, 0] + g1 * r[1, 0] + g2 * r[2, 0]
        kr1 = g0 * r[0, 1] + g1 * r[1, 1] + g2 * r[2, 1]
        kr2 = g0 * r[0, 2] + g1 * r[1, 2] + g2 * r[2, 2]
        t0, t1, t2 = tmp[i, 0] - kr0, tmp[i, 1] - kr1, tmp[i, 2] - kr2
        for j in range(i, m):
            value = tmp[i, j] - (t0 * gain[j, 0] + t1 * gain[j, 1] + t2 * gain[j, 2])
            out_p[i, j] = value
            out_p[j, i] = value
    return distance2


@register_jitable
def ct_arc(x: Vector, dt: float) -> Any:
    """The turn-rate state's arc over dt: (sin psi, cos psi, then `kinematics.arc_turn`'s sin h,
    cos h, sinc h, sin and cos of the mid-arc heading), h = w dt / 2; one sine and cosine pair."""
    sin_psi, cos_psi = math.sin(x[4]), math.cos(x[4])
    sin_h, cos_h, sinc, sin_mid, cos_mid = arc_turn(sin_psi, cos_psi, x[6], dt)
    return sin_psi, cos_psi, sin_h, cos_h, sinc, sin_mid, cos_mid


@register_jitable
def ct_at(x: Vector, dt: float) -> Any:
    """Position (x, y, z) and velocity (v_x, v_y, v_z) of the turn-rate state after dt, without
    noise (the arc of eq. 1, constant v_y)."""
    _, _, sin_h, cos_h, sinc, sm, cm = ct_arc(x, dt)
    chord = x[5] * dt * sinc
    # The heading at the end is the mid-arc one turned by h again.
    s_end, c_end = sm * cos_h + cm * sin_h, cm * cos_h - sm * sin_h
    return (x[0] + chord * sm, x[1] + x[3] * dt, x[2] + chord * cm, x[5] * s_end, x[3],
            x[5] * c_end)


@register_jitable
def ct_jacobian(x: Vector, dt: float) -> Any:
    """The turn-rate arc over dt and its Jacobian d(state after dt)/d state in closed form
    (the oracle's `turn_rate_jacobian`). The Jacobian is the identity but for J[1, 3] = J[4, 6] =
    dt and six entries, returned with `ct_arc`'s values the prediction shares: (sin psi, cos psi,
    sinc h, sin mid, cos mid, J[0, 4], J[0, 5], J[0, 6], J[2, 4], J[2, 5], J[2, 6])."""
    sin_psi, cos_psi, sin_h, cos_h, sinc, sm, cm = ct_arc(x, dt)
    h = 0.5 * x[6] * dt
    if abs(h) < SERIES_BELOW:
        h2 = h * h
        dsinc = h * (-1.0 / 3.0 + h2 * (1.0 / 30.0 + h2 * (-1.0 / 840.0 + h2 / 45360.0)))
    else:
        dsinc = (h * cos_h - sin_h) / (h * h)
    chord = x[5] * dt * sinc
    d_chord_ds = dt * sinc
    d_chord_dw = x[5] * dt * dsinc * 0.5 * dt
    return (sin_psi, cos_psi, sinc, sm, cm, chord * cm, d_chord_ds * sm,
            d_chord_dw * sm + chord * cm * 0.5 * dt, -chord * sm, d_chord_ds * cm,
            d_chord_dw * cm - chord * sm * 0.5 * dt)


@register_jitable
def _add_outer(out: Vector, i0: int, i1: int, i2: int, g0: float, g1: float, g2: float,
               scale: float) -> Any:
    """out += scale g g^T for a g whose only entries are g0, g1, g2 at i0, i1, i2 (a zero
    entry may repeat an index)."""
    out[i0, i0] += scale * g0 * g0
    out[i0, i1] += scale * g0 * g1
    out[i0, i2] += scale * g0 * g2
    out[i1, i0] += scale * g1 * g0
    out[i1, i1] += scale * g1 * g1
    out[i1, i2] += scale * g1 * g2
    out[i2, i0] += scale * g2 * g0
    out[i2, i1] += scale * g2 * g1
    out[i2, i2] += scale * g2 * g2


@register_jitable
def ct_predict(x: Vector, p: Vector, dt: float, accel_std: float, turn_accel_std: float,
               scratch: Record, out_x: Vector, out_p: Vector) -> Any:
    """EKF prediction over dt >= 0: the state on the arc, the covariance through its Jacobian."""
    tmp = scratch.tmp
    sp, cp, sinc, sm, cm, j04, j05, j06, j24, j25, j26 = ct_jacobian(x, dt)
    chord = x[5] * dt * sinc
    out_x[0], out_x[1], out_x[2] = x[0] + chord * sm, x[1] + x[3] * dt, x[2] + chord * cm
    out_x[3], out_x[4], out_x[5], out_x[6] = x[3], x[4] + x[6] * dt, x[5], x[6]
    # J P J^T with J = I + the arc's few off-diagonal entries: rows 0, 1, 2 and 4 of J P gain
    # terms, then the same columns of (J P) J^T.
    for j in range(CT):
        p4, p5, p6 = p[4, j], p[5, j], p[6, j]
        tmp[0, j] = p[0, j] + j04 * p4 + j05 * p5 + j06 * p6
        tmp[1, j] = p[1, j] + dt * p[3, j]
        tmp[2, j] = p[2, j] + j24 * p4 + j25 * p5 + j26 * p6
        tmp[3, j] = p[3, j]
        tmp[4, j] = p4 + dt * p6
        tmp[5, j], tmp[6, j] = p5, p6
    for i in range(CT):
        t3, t4, t5, t6 = tmp[i, 3], tmp[i, 4], tmp[i, 5], tmp[i, 6]
        out_p[i, 0] = tmp[i, 0] + t4 * j04 + t5 * j05 + t6 * j06
        out_p[i, 1] = tmp[i, 1] + t3 * dt
        out_p[i, 2] = tmp[i, 2] + t4 * j24 + t5 * j25 + t6 * j26
        out_p[i, 3] = t3
        out_p[i, 4] = t4 + t6 * dt
        out_p[i, 5], out_p[i, 6] = t5, t6
    # Noise inputs: along-path, turn and vertical accelerations (their gamma vectors' entries).
    half = 0.5 * dt * dt
    a2 = accel_std * accel_std
    _add_outer(out_p, 0, 2, 5, half * sp, half * cp, dt, a2)
    _add_outer(out_p, 4, 6, 6, half, dt, 0.0, turn_accel_std * turn_accel_std)
    _add_outer(out_p, 1, 3, 3, half, dt, 0.0, a2)


@register_jitable
def ct_from_cv(x: Vector, p: Vector, turn_rate_std: float, out_x: Vector, out_p: Vector) -> Any:
    """Start a turn-rate filter from a constant-velocity one (omega = 0, its own variance)."""
    vx, vz = x[3], x[5]
    s = math.hypot(vx, vz)
    safe = s if s > 0 else 1.0
    out_x[0], out_x[1], out_x[2], out_x[3] = x[0], x[1], x[2], x[4]
    out_x[4], out_x[5], out_x[6] = math.atan2(vx, vz), s, 0.0
    # d(new)/d(old): rows 0-3 pick entries 0, 1, 2, 4; rows 4-5 are the heading and speed.
    src = (0, 1, 2, 4)
    j4x, j4z = vz / safe**2, -vx / safe**2
    j5x, j5z = vx / safe, vz / safe
    for i in range(CT):
        for j in range(CT):
            out_p[i, j] = 0.0
    for i in range(6):
        for j in range(6):
            if i < 4:
                if j < 4:
                    out_p[i, j] = p[src[i], src[j]]
                else:
                    aj, bj = (j4x, j4z) if j == 4 else (j5x, j5z)
                    out_p[i, j] = p[src[i], 3] * aj + p[src[i], 5] * bj
            else:
                ai, bi = (j4x, j4z) if i == 4 else (j5x, j5z)
                if j < 4:
                    out_p[i, j] = ai * p[3, src[j]] + bi * p[5, src[j]]
                else:
                    aj, bj = (j4x, j4z) if j == 4 else (j5x, j5z)
                    out_p[i, j] = (ai * (p[3, 3] * aj + p[3, 5] * bj)
                                   + bi * (p[5, 3] * aj + p[5, 5] * bj))
    out_p[6, 6] = turn_rate_std * turn_rate_std


@register_jitable
def _copy(x: Vector, p: Vector, m: int, out_x: Vector, out_p: Vector) -> Any:
    for i in range(m):
        out_x[i] = x[i]
        for j in range(m):
            out_p[i, j] = p[i, j]


@register_jitable
def start_track(st: Record, pos: Vector, r: Vector, vel_std: float, t_cap: float) -> Any:
    """(Re)start the constant-velocity filter at a detection: its position, zero velocity."""
    for i in range(3):
        st.kf_x[i] = pos[i]
        st.kf_x[i + 3] = 0.0
    for i in range(CV):
        for j in range(CV):
            st.kf_p[i, j] = 0.0
    for i in range(3):
        for j in range(3):
            st.kf_p[i, j] = r[i, j]
        st.kf_p[i + 3, i + 3] = vel_std * vel_std
    st.kf_t = t_cap
    st.kf_since = t_cap
    st.kf_count = 1.0
    st.noise_at_start = st.noise_log


@register_jitable
def assumed_noise_px(st: Record, prm: Record) -> Any:
    """The pixel noise the filter assumes now: the configured one, or its online estimate."""
    return prm.meas_px * st.noise_scale


@register_jitable
def adapt_noise(st: Record, prm: Record, distance2: float) -> Any:
    """Move the noise estimate by one innovation's squared Mahalanobis distance (the median
    tracker of `CHI2_3_MEDIAN`), within [the configured noise, NOISE_CEILING_PX]."""
    if not math.isfinite(distance2):
        return
    above = distance2 > CHI2_3_MEDIAN
    if (st.noise_run > 0) == above:
        st.noise_run = st.noise_run + 1.0 if above else st.noise_run - 1.0
    else:
        st.noise_run = 1.0 if above else -1.0
    step = NOISE_STEP * min(abs(st.noise_run), NOISE_RUN_MAX)
    st.noise_log = min(max(st.noise_log + (step if above else -step), 0.0), prm.noise_log_max)
    st.noise_scale = math.exp(0.5 * st.noise_log)


@register_jitable
def _scale_square(a: Vector, m: int, factor: float) -> Any:
    for i in range(m):
        for j in range(m):
            a[i, j] *= factor


@register_jitable
def track(st: Record, prm: Record, z: Vector, valid: bool, t_cap: float, pose: Vector,
          tracking: bool, nominal: Record, scratch: Record) -> Any:
    """The tracker's share of a step: reconstruct, gate, update, keep the tentative track.

    Parameters are one `TRACKER_STATE` record (updated), one `TRACKER_PARAMS` record, the
    delivered features `z` (3), whether they are a detection, their capture time and pose
    (odometry z, x, theta and tilt), whether the filter may update (the controller is
    tracking, or checks a detection against its prediction), the `nominal` record and a
    `TRACKER_SCRATCH` record.

    A detection is gated on its innovation's squared Mahalanobis distance d2. Within `gate` it
    updates the filter; beyond it, it is rejected, unless `robust_after` rejections came in a
    row and d2 is within `gross_gate`: then it updates the filter with a Huber weight (its
    covariance times d2 / gate, so that it sits on the gate) and the rejections do not grow.
    Every innovation within the gross gate moves the noise estimate (`adapt_noise`); one that
    raises it `NOISE_RESTART` over the track's start restarts the track there.

    Returns
    -------
    accepted : bool
        The detection passed the gate, was weighted in, or started a track (without a filter:
        any detection while tracking).
    weighted : bool
        It was weighted in (the law should not take it as it is).
    """
    pos, r = scratch.pos, scratch.r
    use_kf = prm.kalman and valid and tracking
    if use_kf:
        reconstruct(z, pose, nominal.fx, nominal.fy, nominal.width, nominal.dy,
                    assumed_noise_px(st, prm), pos, r)
    start_kf = use_kf and not st.kf_on
    step_kf = use_kf and st.kf_on
    ok = False
    weighted = False
    outgrown = False  # the noise estimate outgrew the one the track started with
    if step_kf:
        use_ct = prm.turn and st.ct_on
        cv_predict(st.kf_x, st.kf_p, max(t_cap - st.kf_t, 0.0), prm.accel_std, scratch.x,
                   scratch.p)
        distance2 = gated_update(scratch.x, scratch.p, CV, pos, r, scratch, scratch.cx,
                                 scratch.cp)
        if use_ct:
            # The turn-rate filter, once started, decides on outliers for both.
            ct_predict(st.ct_x, st.ct_p, max(t_cap - st.ct_t, 0.0), prm.accel_std,
                       prm.turn_accel_std, scratch, scratch.tx, scratch.tp)
            distance2 = gated_update(scratch.tx, scratch.tp, CT, pos, r, scratch, scratch.ux,
                                     scratch.up)
        ok = distance2 <= prm.gate  # NaN fails too
        weighted = (not ok and prm.robust_after > 0 and st.rejections >= prm.robust_after
                    and distance2 <= prm.gross_gate)
        if weighted:
            # Huber: beyond the gate the weight is sqrt(gate / d2), i.e. R / weight^2.
            _scale_square(r, 3, distance2 / prm.gate)
            gated_update(scratch.x, scratch.p, CV, pos, r, scratch, scratch.cx, scratch.cp)
            if use_ct:
                gated_update(scratch.tx, scratch.tp, CT, pos, r, scratch, scratch.ux,
                             scratch.up)
        updated = ok or weighted
        if use_ct:
            _copy(scratch.ux if updated else scratch.tx, scratch.up if updated else scratch.tp,
                  CT, st.ct_x, st.ct_p)
            st.ct_t = t_cap
        _copy(scratch.cx if updated else scratch.x, scratch.cp if updated else scratch.p, CV,
              st.kf_x, st.kf_p)
        if prm.adaptive and distance2 <= prm.gross_gate:  # (a gross outlier tells nothing)
            old_log = st.noise_log
            adapt_noise(st, prm, distance2)
            outgrown = st.noise_log > st.noise_at_start + NOISE_RESTART
            if outgrown:  # it restarts here: R under the new estimate (and without the weight)
                _scale_square(r, 3, math.exp(st.noise_log - old_log) * (
                    prm.gate / distance2 if weighted else 1.0))
    # Tentative for its first `confirm` updates: a detection it would reject restarts it there
    # (the first detection may have been the outlier).
    restart = (step_kf and not ok and not weighted and st.kf_count < prm.confirm) or outgrown
    begin = start_kf or restart
    if prm.kalman:
        accepted = (step_kf and (ok or weighted)) or begin
    else:
        accepted = valid and tracking
    if use_kf:
        st.kf_t = t_cap
    if begin:
        start_track(st, pos, r, prm.vel_std, t_cap)
    elif step_kf and ok:
        st.kf_count += 1.0
    if start_kf:
        st.kf_on = True
    if restart:
        st.ct_on = False
    if (prm.turn and step_kf and not st.ct_on and t_cap - st.kf_since >= prm.turn_warmup
            and math.hypot(st.kf_x[3], st.kf_x[5]) > prm.turn_min_speed):
        # Start the turn-rate filter once the constant-velocity one has seen the target move
        # for a while (its heading is undefined before).
        ct_from_cv(st.kf_x, st.kf_p, prm.turn_rate_std, st.ct_x, st.ct_p)
        st.ct_t = st.kf_t
        st.ct_on = True
    if step_kf and not ok and not weighted and not restart:
        st.rejections += 1.0
    elif accepted and not weighted:
        st.rejections = 0.0
    if accepted:
        st.last_accept = t_cap
        for i in range(3):
            st.seen[i] = z[i]
            st.seen_z[i] = z[i]
        for i in range(4):
            st.seen_pose[i] = pose[i]
    return accepted, weighted


@register_jitable
def seen_position(st: Record, nominal: Record) -> Any:
    """World position of the last accepted detection."""
    return detection_position(st.seen_z, st.seen_pose, nominal.fx, nominal.fy, nominal.width,
                              nominal.dy)


@register_jitable
def turn_active(st: Record, prm: Record) -> Any:
    """The turn-rate filter is the one in use."""
    return prm.turn and st.ct_on


@register_jitable
def filter_state(st: Record, use_turn: bool, at: float) -> Any:
    """The filter's predicted target position and velocity (x, y, z, v_x, v_y, v_z) at `at`."""
    if use_turn:
        return ct_at(st.ct_x, at - st.ct_t)
    d = at - st.kf_t
    x = st.kf_x
    return x[0] + x[3] * d, x[1] + x[4] * d, x[2] + x[5] * d, x[3], x[4], x[5]


@register_jitable
def filter_position(st: Record, use_turn: bool, at: float) -> Any:
    """The filter's predicted target position (x, y, z) at time `at`."""
    px, py, pz, _, _, _ = filter_state(st, use_turn, at)
    return px, py, pz


@register_jitable
def predicted_features(px: float, py: float, pz: float, oz: float, ox: float,
                       sin_oth: float, cos_oth: float, sin_phi: float, cos_phi: float,
                       nominal: Record) -> Any:
    """A predicted target position re-projected (eq. 2) from the odometry (its position, and
    its heading's and the tilt's sines and cosines): (x_i, y_i, d_x, depth).

    The features are computed at depth 1 m where the depth is below `MIN_DEPTH` (the caller
    checks the depth).
    """
    x_c, y_c, z_c = camera_coordinates_rotated(oz, ox, sin_oth, cos_oth, sin_phi, cos_phi, px,
                                               py, pz, nominal.dy)
    x_i, y_i, d_x = features_from_camera(x_c, y_c, z_c if z_c > MIN_DEPTH else 1.0, nominal.fx,
                                         nominal.fy, nominal.width)
    return x_i, y_i, d_x, z_c


@register_jitable
def predicted_spread(st: Record, prm: Record, use_turn: bool, at: float, oz: float, ox: float,
                     sin_oth: float, cos_oth: float, sin_phi: float, cos_phi: float,
                     nominal: Record, scratch: Record) -> Any:
    """One-sigma spread (sigma_x, sigma_y) [px] of the predicted box centre at `at`: the active
    filter's position covariance predicted to then, carried into the image through the
    Jacobian of (x_i, y_i) (eq. 2) at the predicted position; inf behind the camera."""
    if use_turn:
        ct_predict(st.ct_x, st.ct_p, max(at - st.ct_t, 0.0), prm.accel_std, prm.turn_accel_std,
                   scratch, scratch.tx, scratch.tp)
        x, p = scratch.tx, scratch.tp
    else:
        cv_predict(st.kf_x, st.kf_p, max(at - st.kf_t, 0.0), prm.accel_std, scratch.x,
                   scratch.p)
        x, p = scratch.x, scratch.p
    x_c, y_c, z_c = camera_coordinates_rotated(oz, ox, sin_oth, cos_oth, sin_phi, cos_phi, x[0],
                                               x[1], x[2], nominal.dy)
    if not z_c > MIN_DEPTH:
        return np.inf, np.inf
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotation_of(sin_oth, cos_oth, sin_phi,
                                                               cos_phi)
    # d x_i / d X_c = (-f_x / z_c, 0, f_x x_c / z_c^2), d y_i / d X_c = (0, f_y / z_c,
    # -f_y y_c / z_c^2); through R to the world: g = R^T a.
    a0, a2 = -nominal.fx / z_c, nominal.fx * x_c / (z_c * z_c)
    b1, b2 = nominal.fy / z_c, -nominal.fy * y_c / (z_c * z_c)
    g0, g1, g2 = a0 * r00 + a2 * r20, a0 * r01 + a2 * r21, a0 * r02 + a2 * r22
    h0, h1, h2 = b1 * r10 + b2 * r20, b1 * r11 + b2 * r21, b1 * r12 + b2 * r22
    var_x = (g0 * (p[0, 0] * g0 + p[0, 1] * g1 + p[0, 2] * g2)
             + g1 * (p[1, 0] * g0 + p[1, 1] * g1 + p[1, 2] * g2)
             + g2 * (p[2, 0] * g0 + p[2, 1] * g1 + p[2, 2] * g2))
    var_y = (h0 * (p[0, 0] * h0 + p[0, 1] * h1 + p[0, 2] * h2)
             + h1 * (p[1, 0] * h0 + p[1, 1] * h1 + p[1, 2] * h2)
             + h2 * (p[2, 0] * h0 + p[2, 1] * h1 + p[2, 2] * h2))
    return math.sqrt(max(var_x, 0.0)), math.sqrt(max(var_y, 0.0))
