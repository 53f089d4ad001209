"""Eq. 5 derived symbolically (sympy) from eq. 1-2 and the diffeomorphism, compared entry by entry
with the code; det B_i in closed form; SI zero exactly where det B_i is."""

import math

import numpy as np
import pytest
import sympy as sp
from hypothesis import given
from hypothesis import strategies as st

from tests.strategies import cameras, reals, states, target_from, velocities
from tiltrack.model.image_model import det_b, image_model_matrices, singularity_index
from tiltrack.model.projection import camera_coordinates, features_from_camera

t = sp.Symbol("t")
fx, fy, W, dy = sp.symbols("f_x f_y W delta_y", positive=True)
v, w, w_t = sp.symbols("v w w_t")
vx, vy, vz = sp.symbols("v_x v_y v_z")
zm, xm, th, phi, xt, yt, zt = (sp.Function(n)(t) for n in ("z_m", "x_m", "theta", "phi",
                                                           "x_t", "y_t", "z_t"))
R = sp.Matrix([
    [sp.cos(th), 0, -sp.sin(th)],
    [-sp.sin(phi) * sp.sin(th), sp.cos(phi), -sp.sin(phi) * sp.cos(th)],
    [sp.cos(phi) * sp.sin(th), sp.sin(phi), sp.cos(phi) * sp.cos(th)],
])
Xc = R * sp.Matrix([xt - xm, yt, zt - zm]) - sp.Matrix([0, dy, 0])  # eq. 2
Xi = sp.Matrix([-fx * Xc[0] / Xc[2], fy * Xc[1] / Xc[2], fx * W / Xc[2]])
# Eq. 1: the rates of every state.
rates = {zm.diff(t): v * sp.cos(th), xm.diff(t): v * sp.sin(th), th.diff(t): w,
         phi.diff(t): w_t, xt.diff(t): vx, yt.diff(t): vy, zt.diff(t): vz}
plain = dict(zip((zm, xm, th, phi, xt, yt, zt), sp.symbols("zm xm th phi xt yt zt"), strict=True))
Xi_dot = Xi.diff(t).subs(rates).subs(plain)
B_sym = Xi_dot.jacobian([v, w, w_t])
free = Xi_dot.subs({v: 0, w: 0, w_t: 0})  # A_i X_i + C_i
Xi_plain = Xi.subs(plain)
A1_sym = free[2] / Xi_plain[2]  # C_3 = 0, so the d_x row gives A1
C_sym = sp.Matrix([free[0] - A1_sym * Xi_plain[0], free[1] - A1_sym * Xi_plain[1], 0])
ARGS = (*sp.symbols("zm xm th phi xt yt zt"), fx, fy, W, dy, vx, vy, vz)
B_num = sp.lambdify(ARGS, B_sym, "numpy")
A1_num = sp.lambdify(ARGS, A1_sym, "numpy")
C_num = sp.lambdify(ARGS, C_sym, "numpy")


def numeric_args(state: dict[str, float], cam: dict[str, float],
                 vel: tuple[float, float, float]) -> tuple[float, ...]:
    return (state["robot_z"], state["robot_x"], state["heading"], state["tilt"],
            *target_from(state), cam["fx"], cam["fy"], cam["width"], cam["dy"], *vel)


def code_model(state: dict[str, float], cam: dict[str, float],
               vel: tuple[float, float, float]) -> tuple[np.ndarray, ...]:
    x_c, y_c, z_c = camera_coordinates(state["robot_z"], state["robot_x"], state["heading"],
                                       state["tilt"], *target_from(state), cam["dy"])
    x_i = np.array(features_from_camera(x_c, y_c, z_c, cam["fx"], cam["fy"], cam["width"]))
    a, b, c = image_model_matrices(x_i, state["tilt"], state["heading"], np.array(vel),
                                   cam["fx"], cam["fy"], cam["width"], cam["dy"])
    return x_i, a, b, c


@given(states, cameras, velocities)
def test_code_matches_symbolic_derivation_entry_by_entry(
        state: dict[str, float], cam: dict[str, float], vel: tuple[float, float, float]) -> None:
    args = numeric_args(state, cam, vel)
    _, a, b, c = code_model(state, cam, vel)
    b_ref = np.array(B_num(*args), dtype=float)
    for i in range(3):
        for j in range(3):
            assert math.isclose(b[i, j], b_ref[i, j], rel_tol=1e-9,
                                abs_tol=1e-9 * np.max(np.abs(b_ref))), (i, j)
    a_ref = A1_num(*args)
    np.testing.assert_allclose(a, [a_ref, a_ref, a_ref], rtol=1e-9, atol=1e-12)
    c_ref = np.array(C_num(*args), dtype=float).ravel()
    np.testing.assert_allclose(c, c_ref, rtol=1e-9, atol=1e-9 * (np.max(np.abs(c_ref)) + 1))


@pytest.mark.long
def test_symbolic_det_b_equals_the_closed_form() -> None:
    # In the camera-frame coordinates the derivation gives B_i as a function of (x_c, y_c, z_c,
    # phi); its determinant must simplify to the closed form of det_b (design notes, sec. 1).
    x_c, y_c, z_c = sp.symbols("x_c y_c z_c", real=True)
    phi_ = sp.Symbol("phi")
    # Solve X_t - X_m from X_c: R is orthonormal, so X_t - X_m = R^T (X_c + [0, dy, 0]).
    R_ = R.subs(plain)
    rel = R_.T * sp.Matrix([x_c, y_c + dy, z_c])
    sub = {sp.Symbol("xt"): sp.Symbol("xm") + rel[0], sp.Symbol("yt"): rel[1],
           sp.Symbol("zt"): sp.Symbol("zm") + rel[2]}
    B_cam = sp.simplify(B_sym.subs(sub))
    det_sym = sp.simplify(B_cam.det())
    # The closed form, with the features of the same point.
    y_i, d_x = fy * y_c / z_c, fx * W / z_c  # det B_i does not depend on x_i
    S = fy * dy / (fx * W)
    closed = -(fy * d_x**2 / W) * (sp.cos(phi_) - (y_i + S * d_x) * sp.sin(phi_) / fy) ** 2
    assert sp.simplify(det_sym - closed) == 0


@given(states, cameras, velocities)
def test_closed_form_det_equals_numeric_determinant(
        state: dict[str, float], cam: dict[str, float], vel: tuple[float, float, float]) -> None:
    x_i, _, b, _ = code_model(state, cam, vel)
    closed = det_b(*x_i, state["tilt"], cam["fx"], cam["fy"], cam["width"], cam["dy"])
    numeric = np.linalg.det(b)
    scale = abs(np.prod(np.linalg.norm(b, axis=1)))  # Hadamard's bound on |det|
    assert abs(closed - numeric) <= 1e-9 * scale
    assert closed <= 0.0  # a negative perfect square: det B_i never changes sign


@given(reals(0.05, 1.4), reals(5, 200), cameras)
def test_si_is_zero_exactly_where_det_is(tilt: float, d_x: float, cam: dict[str, float]) -> None:
    fx_, fy_, w_, dy_ = cam["fx"], cam["fy"], cam["width"], cam["dy"]
    s = fy_ * dy_ / (fx_ * w_)
    y_singular = fy_ / math.tan(tilt) - s * d_x  # on the set of eq. 10
    for y_i in (y_singular, y_singular + 3.0, y_singular - 7.0):
        si = singularity_index(y_i, d_x, tilt, fx_, fy_, w_, dy_)
        det = det_b(0.0, y_i, d_x, tilt, fx_, fy_, w_, dy_)
        # det B_i = -(d_x^2 cos^2 phi / (W f_y)) SI^2: one vanishes where the other does.
        expected = -(d_x**2 * math.cos(tilt) ** 2 / (w_ * fy_)) * si**2
        assert det == pytest.approx(expected, rel=1e-9, abs=1e-9 * fy_ * d_x**2 / w_)
    si_singular = singularity_index(y_singular, d_x, tilt, fx_, fy_, w_, dy_)
    assert si_singular < 1e-9 * (fy_ + abs(y_singular))


@given(st.integers(0, 2))
def test_det_does_not_depend_on_heading_or_target_velocity(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x_i = np.array([12.0, -5.0, 30.0])
    dets = [np.linalg.det(image_model_matrices(x_i, 0.3, rng.uniform(-3, 3), rng.uniform(-1, 1, 3),
                                               300.0, 310.0, 0.12, 0.05)[1]) for _ in range(4)]
    np.testing.assert_allclose(dets, dets[0], rtol=1e-12)
