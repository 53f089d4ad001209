"""The baseline controllers, compiled: what a researcher would use instead of eq. 12.

Each takes the law's features (the filter's estimate, or the detection) and returns a command
(v, w, w_t) that then goes through the same supervisor, limits and actuators as eq. 12
(`tiltrack.control.controller`, `[controller] kind`):
- `ibvs`: image-based visual servoing in the style of ViSP's vpServo, u = lambda L^+ (X_f - X)
  with the interaction matrix L = B_i of eq. 5 (the image rates the command causes) and no
  feed-forward; near the singular set of eq. 10 a damped least-squares (Levenberg-Marquardt)
  inverse, (L^T L + mu^2 I)^-1 L^T, with mu growing as SI falls below the supervisor's
  threshold. With lambda_i = rho_i beta_i and a static target it is eq. 12 exactly.
- `pid`: decoupled PID channels on the image errors, as person-following nodes do it: w from
  x_e, w_t from y_e, v from d_e (as the range error it means, z_c - z_c*).
- `pbvs`: position-based: the target's position reconstructed from the features (eq. 2
  inverted) and the odometry, a unicycle pursuit to the standoff range z_c* with the target's
  estimated velocity fed forward, and the tilt pointed at it. It centres the target (it does not
  take the desired x_i, y_i).
- `learned`: a linear policy u = W s, its 3 x 6 weights W learned by CMA-ES on the tuning
  scenario (`tiltrack.experiments.learning`), on s = (the PID's three errors, the target's
  estimated velocity in the robot's frame: forward, across, up). With no error and a still
  target it commands nothing, so a static target is its equilibrium.
"""

import math
from typing import Any

from numba.extending import register_jitable

from tiltrack._jit import Record, Vector
from tiltrack.controllers import controller_code
from tiltrack.model.image_model import image_model_entries_rotated

__all__ = ["KIND_IBVS", "KIND_LEARNED", "KIND_PBVS", "KIND_PID", "KIND_TSAI_SONG"]

KIND_TSAI_SONG, KIND_IBVS, KIND_PID, KIND_PBVS, KIND_LEARNED = (
    controller_code(kind) for kind in ("tsai_song", "ibvs", "pid", "pbvs", "learned"))
"""`[controller] kind` codes, as registered (`tiltrack.controllers`)."""


@register_jitable
def interaction_matrix(feats: Vector, sin_phi: float, cos_phi: float, sin_heading: float,
                       cos_heading: float, nominal: Record) -> Any:
    """B_i of eq. 5 at the features (row by row, nine entries): the image rates per unit of
    (v, w, w_t), the interaction matrix of this robot and camera."""
    (_, _, b11, b12, b13, b21, b22, b23, b31, b32, b33, _, _, _) = image_model_entries_rotated(
        feats[0], feats[1], feats[2], sin_phi, cos_phi, sin_heading, cos_heading, 0.0, 0.0, 0.0,
        nominal.fx, nominal.fy, nominal.width, nominal.dy)
    return b11, b12, b13, b21, b22, b23, b31, b32, b33


@register_jitable
def ibvs_command(feats: Vector, sin_phi: float, cos_phi: float, sin_heading: float,
                 cos_heading: float, desired: Vector, gain: Vector, damping: float, si: float,
                 si_on: float, nominal: Record) -> Any:
    """u = (L^T L + mu^2 I)^-1 L^T lambda (X_f - X): (v, w, w_t, det L).

    mu = damping (1 - SI / si_on) below si_on, 0 above (the plain pseudo-inverse, which for a
    square L of full rank is its inverse).
    """
    l11, l12, l13, l21, l22, l23, l31, l32, l33 = interaction_matrix(
        feats, sin_phi, cos_phi, sin_heading, cos_heading, nominal)
    r0 = gain[0] * (desired[0] - feats[0])
    r1 = gain[1] * (desired[1] - feats[1])
    r2 = gain[2] * (desired[2] - feats[2])
    mu = damping * (1.0 - si / si_on) if si_on > 0 and si < si_on else 0.0
    mu2 = mu * mu
    # M = L^T L + mu^2 I (symmetric) and g = L^T r.
    m00 = l11 * l11 + l21 * l21 + l31 * l31 + mu2
    m01 = l11 * l12 + l21 * l22 + l31 * l32
    m02 = l11 * l13 + l21 * l23 + l31 * l33
    m11 = l12 * l12 + l22 * l22 + l32 * l32 + mu2
    m12 = l12 * l13 + l22 * l23 + l32 * l33
    m22 = l13 * l13 + l23 * l23 + l33 * l33 + mu2
    g0 = l11 * r0 + l21 * r1 + l31 * r2
    g1 = l12 * r0 + l22 * r1 + l32 * r2
    g2 = l13 * r0 + l23 * r1 + l33 * r2
    c00, c01, c02 = m11 * m22 - m12 * m12, m02 * m12 - m01 * m22, m01 * m12 - m02 * m11
    c11, c12, c22 = m00 * m22 - m02 * m02, m02 * m01 - m00 * m12, m00 * m11 - m01 * m01
    det_m = m00 * c00 + m01 * c01 + m02 * c02
    v = (c00 * g0 + c01 * g1 + c02 * g2) / det_m
    w = (c01 * g0 + c11 * g1 + c12 * g2) / det_m
    w_t = (c02 * g0 + c12 * g1 + c22 * g2) / det_m
    det_l = (l11 * (l22 * l33 - l23 * l32) + l12 * (l23 * l31 - l21 * l33)
             + l13 * (l21 * l32 - l22 * l31))
    return v, w, w_t, det_l


@register_jitable
def pid_errors(feats: Vector, desired: Vector, nominal: Record) -> Any:
    """The PID baseline's channel errors: the range error z_c - z_c* [m] (from d_x: v), and
    x_e / f_x, -y_e / f_y [rad] (w, w_t): each positive where its command should be."""
    z_c = nominal.fx * nominal.width / feats[2]
    z_star = nominal.fx * nominal.width / desired[2]
    return (z_c - z_star, (desired[0] - feats[0]) / nominal.fx,
            -(desired[1] - feats[1]) / nominal.fy)


@register_jitable
def pid_command(feats: Vector, desired: Vector, law: Record, prm: Record, nominal: Record,
                dt: float) -> Any:
    """The decoupled PID baseline: (v, w, w_t); its integrators and last errors in `law`
    (`base_i`, `base_e`, `base_on`) are advanced by the caller through `pid_advance`."""
    e0, e1, e2 = pid_errors(feats, desired, nominal)
    first = not law.base_on
    d0 = 0.0 if first else (e0 - law.base_e[0]) / dt
    d1 = 0.0 if first else (e1 - law.base_e[1]) / dt
    d2 = 0.0 if first else (e2 - law.base_e[2]) / dt
    v = prm.pid_kp[0] * e0 + prm.pid_ki[0] * law.base_i[0] + prm.pid_kd[0] * d0
    w = prm.pid_kp[1] * e1 + prm.pid_ki[1] * law.base_i[1] + prm.pid_kd[1] * d1
    w_t = prm.pid_kp[2] * e2 + prm.pid_ki[2] * law.base_i[2] + prm.pid_kd[2] * d2
    return v, w, w_t


@register_jitable
def pid_advance(feats: Vector, desired: Vector, law: Record, nominal: Record, dt: float,
                running: bool, held_v: bool, held_w: bool, held_wt: bool) -> Any:
    """After a step: integrate the PID baseline's errors and keep them for the derivative
    while it drives the robot; otherwise reset it (it starts afresh when it drives again).

    A channel whose command the limits cut this step (`held_*`: the robot's speed or
    acceleration limits) does not integrate: the clamping anti-windup of a PID on a robot with
    limits, which would otherwise wind its integral up while the wheels saturate."""
    if not running:
        law.base_on = False
        for i in range(3):
            law.base_i[i] = 0.0
        return
    e0, e1, e2 = pid_errors(feats, desired, nominal)
    if not held_v:
        law.base_i[0] += e0 * dt
    if not held_w:
        law.base_i[1] += e1 * dt
    if not held_wt:
        law.base_i[2] += e2 * dt
    law.base_e[0], law.base_e[1], law.base_e[2] = e0, e1, e2
    law.base_on = True


@register_jitable
def pbvs_command(feats: Vector, oz: float, ox: float, oth: float, phi: float, sin_oth: float,
                 cos_oth: float, sin_phi: float, cos_phi: float, v_ff: Vector, desired: Vector,
                 gain: Vector, nominal: Record) -> Any:
    """The position-based baseline: (v, w, w_t).

    The target at X_t = X_m + R(phi, theta)^T (X_c + [0, dy, 0]^T) (eq. 2 inverted at the
    odometry), its horizontal range rho, height h and bearing error alpha (wrapped):
    v = k_r (r - z_c*) cos alpha + V_t . heading, w = k_a alpha + d(bearing)/dt,
    w_t = k_t (phi* - phi) + d(elevation)/dt, where r = sqrt(rho^2 + h^2 - dy^2) is the depth
    the target would have on the optical axis, phi* = atan2(h, rho) - asin(dy / sqrt(rho^2 +
    h^2)) the tilt that puts it there (the camera sits dy above the head centre), z_c* = f_x W
    / d_x*; the rates are those the target's velocity V_t causes with the robot still.
    """
    fx, fy, width, dy = nominal.fx, nominal.fy, nominal.width, nominal.dy
    z_c = fx * width / feats[2]
    c0, c1, c2 = -feats[0] * width / feats[2], feats[1] * z_c / fy + dy, z_c
    # Rows of R(phi, theta) (tiltrack.geometry.rotation_world_to_camera); X_t - X_m = R^T X_c.
    r00, r01, r02 = cos_oth, 0.0, -sin_oth
    r10, r11, r12 = -sin_phi * sin_oth, cos_phi, -sin_phi * cos_oth
    r20, r21, r22 = cos_phi * sin_oth, sin_phi, cos_phi * cos_oth
    dx = r00 * c0 + r10 * c1 + r20 * c2
    h = r01 * c0 + r11 * c1 + r21 * c2
    dz = r02 * c0 + r12 * c1 + r22 * c2
    rho2 = dx * dx + dz * dz
    rho = math.sqrt(rho2)
    reach2 = rho2 + h * h
    r = math.sqrt(max(reach2 - dy * dy, 0.0))
    a = math.atan2(dx, dz) - oth
    alpha = math.atan2(math.sin(a), math.cos(a))
    vx, vy, vz = v_ff[0], v_ff[1], v_ff[2]
    bearing_rate = (dz * vx - dx * vz) / rho2 if rho2 > 0 else 0.0
    rho_rate = (dx * vx + dz * vz) / rho if rho > 0 else 0.0
    elevation_rate = (rho * vy - h * rho_rate) / reach2 if reach2 > 0 else 0.0
    aim = math.atan2(h, rho) - math.asin(min(dy / math.sqrt(reach2), 1.0)) if reach2 > 0 \
        else phi
    z_star = fx * width / desired[2]
    v = gain[0] * (r - z_star) * math.cos(alpha) + vx * sin_oth + vz * cos_oth
    w = gain[1] * alpha + bearing_rate
    w_t = gain[2] * (aim - phi) + elevation_rate
    return v, w, w_t


@register_jitable
def learned_inputs(feats: Vector, desired: Vector, sin_oth: float, cos_oth: float,
                   v_ff: Vector, nominal: Record) -> Any:
    """The learned policy's inputs (`tiltrack.control.laws.LEARNED_INPUTS`): the PID's errors
    (z_c - z_c* [m], x_e / f_x, -y_e / f_y [rad]) and the target's velocity V_t in the frame of
    the robot's heading (forward, across to its right, up) [m/s]."""
    e0, e1, e2 = pid_errors(feats, desired, nominal)
    vx, vy, vz = v_ff[0], v_ff[1], v_ff[2]
    return e0, e1, e2, vx * sin_oth + vz * cos_oth, vx * cos_oth - vz * sin_oth, vy


@register_jitable
def learned_command(feats: Vector, desired: Vector, sin_oth: float, cos_oth: float,
                    v_ff: Vector, weights: Vector, nominal: Record) -> Any:
    """The learned linear policy: (v, w, w_t) = W s, W's rows (v, w, w_t) in `weights` one
    after another, s = `learned_inputs`."""
    s = learned_inputs(feats, desired, sin_oth, cos_oth, v_ff, nominal)
    n = len(s)
    u0, u1, u2 = 0.0, 0.0, 0.0
    for j in range(n):
        u0 += weights[j] * s[j]
        u1 += weights[n + j] * s[j]
        u2 += weights[2 * n + j] * s[j]
    return u0, u1, u2


@register_jitable
def baseline_command(kind: int, feats: Vector, oz: float, ox: float, oth: float, phi: float,
                     sin_oth: float, cos_oth: float, sin_phi: float, cos_phi: float,
                     v_ff: Vector, desired: Vector, si: float, law: Record, prm: Record,
                     nominal: Record, dt: float) -> Any:
    """The command of a baseline `kind` (not KIND_TSAI_SONG): (v, w, w_t, det B_i)."""
    if kind == KIND_IBVS:
        return ibvs_command(feats, sin_phi, cos_phi, sin_oth, cos_oth, desired, prm.ibvs_gain,
                            prm.ibvs_damping, si, prm.si_goal, nominal)
    l11, l12, l13, l21, l22, l23, l31, l32, l33 = interaction_matrix(
        feats, sin_phi, cos_phi, sin_oth, cos_oth, nominal)
    det = (l11 * (l22 * l33 - l23 * l32) + l12 * (l23 * l31 - l21 * l33)
           + l13 * (l21 * l32 - l22 * l31))
    if kind == KIND_PID:
        v, w, w_t = pid_command(feats, desired, law, prm, nominal, dt)
    elif kind == KIND_LEARNED:
        v, w, w_t = learned_command(feats, desired, sin_oth, cos_oth, v_ff,
                                    prm.learned_weights, nominal)
    else:
        v, w, w_t = pbvs_command(feats, oz, ox, oth, phi, sin_oth, cos_oth, sin_phi, cos_phi,
                                 v_ff, desired, prm.pbvs_gain, nominal)
    return v, w, w_t, det
