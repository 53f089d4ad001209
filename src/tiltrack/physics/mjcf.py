"""The robot, its camera, the target and the floor as an MJCF model, made from a scenario.

Frames. MuJoCo's world is z-up; the paper's (design notes sec. 3) is x left, y up, z forward.
A point (x, y, z) of the paper is (z, x, y + head_height) here: forward, left, up, with the
floor at 0 and the head centre (the paper's y = 0) at `world.head_height`. The heading theta is
the base's yaw; a positive tilt raises the camera's axis. The camera sits `camera.dy` above the
tilt axis on the tilting head and looks along the head's forward axis, with the scenario's
intrinsics as MuJoCo takes them (focal length and principal point in pixels, the resolution).
"""

import math
from typing import Any

import numpy as np

from tiltrack.detectors import scene_of
from tiltrack.params import CASTER_MASS_KG, HEAD_BOX_M, Scenario

__all__ = ["CAMERA", "JOINTS", "SENSOR_SIZE_M", "TARGET", "TEXTURE_FILE", "plate_facing",
           "robot_mjcf", "target_texture", "to_mujoco"]

CAMERA = "eye"
TARGET = "target"
JOINTS = ("wheel_right", "wheel_left", "tilt")
"""The model's driven joints, each with an actuator of the same name."""
SENSOR_SIZE_M = 0.0036
"""[m] The sensor's width (its height follows the pixels' aspect): MuJoCo needs a size to place
focal lengths in pixels on; it does not change the image."""
TEXTURE_FILE = "target.png"
_PLATE_HALF_THICKNESS = 0.001  # [m]
_WALL_MARGIN = 4.0  # [m] beyond the robot's and the target's start
_WHEEL_WIDTH = 0.02  # [m]
_CASTER_RADIUS_MAX = 0.02  # [m]


def to_mujoco(x: Any, y: Any, z: Any, head_height: float) -> tuple[Any, Any, Any]:
    """A paper-frame point's MuJoCo coordinates (forward, left, up).

    Parameters
    ----------
    x, y, z : float or ndarray
        The point in the paper's frame: left, up (from the head centre), forward [m].
    head_height : float
        The head centre's height above the floor [m] (`params.World.head_height`).

    Returns
    -------
    tuple of float or ndarray
        (z, x, y + head_height).
    """
    return z, x, y + head_height


def _f(value: float) -> str:
    return f"{value:.12g}"


def robot_mjcf(scenario: Scenario, texture_file: str = TEXTURE_FILE) -> str:
    """The MJCF model of a scenario's robot, camera, target, floor and walls.

    Parameters
    ----------
    scenario : Scenario
        Its `[world]` keys give the physics (`params.World`), `[robot]` the wheel base and the
        start, `[camera]` the intrinsics and dy, `[actuators]` the tilt range and rate limit,
        `[target]` the target's size and start, `[vision]` its look: the ball in its colour
        (no detector, 'blob'), the ArUco marker ('aruco') or the face ('face') on a thin
        plate (`target_texture`).
    texture_file : str
        The plate's texture, as the model names it (`target_texture`'s PNG under that name in
        the assets, or a file beside the model).

    Returns
    -------
    str
        The model, for `mujoco.MjModel.from_xml_string` (or a file MuJoCo's viewer opens).
    """
    s, w = scenario, scenario.world
    cam, rob, tgt, act = s.camera, s.robot, s.target, s.actuators
    r, base, h = w.wheel_radius, rob.wheel_base, w.head_height
    caster = min(_CASTER_RADIUS_MAX, 0.9 * r)
    body_width = max(base - 2 * _WHEEL_WIDTH, 0.02)
    tz, tx, ty = to_mujoco(tgt.x, tgt.y, tgt.z, h)
    friction = f'{_f(w.friction)} 0.005 0.0001'
    # The stiffest contact MuJoCo keeps stable at this step (a time constant of two steps,
    # critically damped): the wheels sink least, so they roll on nearly their own radius.
    contact = f"{_f(2 * w.timestep)} 1"
    rate = act.max_tilt_rate
    tilt_ctrl = "" if rate == float("inf") else f' ctrlrange="{_f(-rate)} {_f(rate)}"'
    if w.tilt_servo == "velocity":
        tilt = (f'<velocity name="tilt" joint="tilt" kv="{_f(w.tilt_gain)}"{tilt_ctrl} '
                f'forcerange="{_f(-w.tilt_torque)} {_f(w.tilt_torque)}"/>')
    else:
        tilt = (f'<position name="tilt" joint="tilt" kp="{_f(w.tilt_gain)}" dampratio="1" '
                f'ctrlrange="{_f(act.tilt_min)} {_f(act.tilt_max)}" '
                f'forcerange="{_f(-w.tilt_torque)} {_f(w.tilt_torque)}"/>')
    wheel_force = f'forcerange="{_f(-w.wheel_torque)} {_f(w.wheel_torque)}"'
    sensor_h = SENSOR_SIZE_M * cam.image_height / cam.image_width
    head_box = " ".join(_f(v) for v in HEAD_BOX_M)
    target_geom, assets = _target_look(s, texture_file)
    walls = _walls(s)
    # MuJoCo's principal point is an offset from the image centre, x right and y up, in
    # coordinates whose pixel k spans [k, k + 1]; the project's (OpenCV's) pixel k is centred
    # on k.
    principal = (0.5 * cam.image_width - cam.cx - 0.5, 0.5 * cam.image_height - cam.cy - 0.5)
    wheels = "\n".join(
        f'''      <body name="{name}" pos="0 {_f(side * base / 2)} 0">
        <joint name="{name}" type="hinge" axis="0 1 0" armature="{_f(w.wheel_armature)}"/>
        <geom name="{name}" type="cylinder" size="{_f(r)} {_f(_WHEEL_WIDTH / 2)}"
              euler="1.5707963267948966 0 0" mass="{_f(w.wheel_mass)}" contype="0"
              conaffinity="0" rgba="0.1 0.1 0.1 1"/>
        <geom name="{name}_contact" type="sphere" size="{_f(r)}" mass="0" friction="{friction}"
              solref="{contact}" group="3"/>
      </body>''' for name, side in (("wheel_right", -1), ("wheel_left", 1)))
    casters = "\n".join(
        f'''      <geom name="caster_{end}" type="sphere" size="{_f(caster)}"
            pos="{_f(sign * (w.body_length / 2 - caster))} 0 {_f(caster - r)}"
            priority="1" condim="1" friction="0 0 0" solref="{contact}" mass="{_f(CASTER_MASS_KG)}"
            rgba="0.6 0.6 0.6 1"/>'''
        for end, sign in (("front", 1), ("back", -1)))
    return f'''<mujoco model="tiltrack {s.name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{_f(w.timestep)}" integrator="Euler" cone="elliptic" impratio="10"/>
  <visual>
    <global offwidth="{cam.image_width}" offheight="{cam.image_height}"/>
    <quality shadowsize="0"/>
  </visual>
{assets}
  <worldbody>
    <light name="sun" pos="0 0 4" dir="0 0 -1" directional="true" castshadow="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" friction="{friction}" solref="{contact}"
          material="floor"/>
    <body name="base" pos="{_f(rob.z)} {_f(rob.x)} {_f(r)}" euler="0 0 {_f(rob.theta)}">
      <freejoint name="base"/>
      <geom name="body" type="box" size="{_f(w.body_length / 2)} {_f(body_width / 2)} {_f(w.body_height / 2)}"
            pos="0 0 {_f(w.body_height / 2)}" mass="{_f(w.body_mass)}" contype="0" conaffinity="0"
            rgba="0.2 0.35 0.6 1"/>
{casters}
{wheels}
      <body name="head" pos="0 0 {_f(h - r)}">
        <joint name="tilt" type="hinge" axis="0 -1 0" range="{_f(act.tilt_min)} {_f(act.tilt_max)}"
               armature="{_f(w.tilt_armature)}"/>
        <geom name="head" type="box" size="{head_box}" mass="{_f(w.head_mass)}" contype="0"
              conaffinity="0" rgba="0.2 0.2 0.2 1"/>
        <camera name="{CAMERA}" pos="0 0 {_f(cam.dy)}" xyaxes="0 -1 0 0 0 1"
                focalpixel="{_f(cam.fx)} {_f(cam.fy)}"
                principalpixel="{_f(principal[0])} {_f(principal[1])}"
                resolution="{cam.image_width} {cam.image_height}"
                sensorsize="{_f(SENSOR_SIZE_M)} {_f(sensor_h)}"/>
      </body>
    </body>
    <body name="{TARGET}" mocap="true" pos="{_f(tz)} {_f(tx)} {_f(ty)}">
      {target_geom}
    </body>
{walls}
  </worldbody>
  <actuator>
    <velocity name="wheel_right" joint="wheel_right" kv="{_f(w.wheel_gain)}" {wheel_force}/>
    <velocity name="wheel_left" joint="wheel_left" kv="{_f(w.wheel_gain)}" {wheel_force}/>
    {tilt}
  </actuator>
</mujoco>
'''


def _ball_rgba() -> str:
    from tiltrack.vision.render import BALL_BGR  # the colour the blob detector is set for

    b, g, r = BALL_BGR
    return f"{_f(r / 255)} {_f(g / 255)} {_f(b / 255)} 1"


def _target_look(scenario: Scenario, texture_file: str) -> tuple[str, str]:
    """The target's geom, and the assets (materials, textures) of the scene."""
    look = scene_of(scenario.vision.detector)
    floor = ('    <texture name="grid" type="2d" builtin="checker" width="256" height="256" '
             'rgb1="0.5 0.5 0.47" rgb2="0.42 0.42 0.4"/>\n'
             '    <material name="floor" texture="grid" texrepeat="8 8" texuniform="true"/>\n'
             '    <material name="wall" rgba="0.75 0.78 0.8 1"/>')
    if look == "ball":
        geom = (f'<geom name="{TARGET}" type="sphere" size="{_f(scenario.target.width / 2)}" '
                f'contype="0" conaffinity="0" material="{TARGET}"/>')
        # Lit mostly by itself and without a highlight: its rim keeps the colour the blob
        # detector is set for (a shaded rim falls below its least value and saturation).
        ball = (f'    <material name="{TARGET}" rgba="{_ball_rgba()}" emission="0.7" '
                f'specular="0" shininess="0"/>')
        return geom, f"  <asset>\n{floor}\n{ball}\n  </asset>"
    from tiltrack.vision.render import MARKER_MARGIN

    half = 0.5 * scenario.target.width * ((1 + 2 * MARKER_MARGIN) if look == "marker" else 1)
    vertices, faces, texcoords = _plate(half)
    assets = (f"  <asset>\n{floor}\n"
              f'    <texture name="{TARGET}" type="2d" file="{texture_file}"/>\n'
              f'    <material name="{TARGET}" texture="{TARGET}" emission="0.4" '
              f'specular="0"/>\n'
              f'    <mesh name="{TARGET}" vertex="{vertices}" face="{faces}" '
              f'texcoord="{texcoords}"/>\n  </asset>')
    geom = (f'<geom name="{TARGET}" type="mesh" mesh="{TARGET}" material="{TARGET}" '
            f'contype="0" conaffinity="0"/>')
    return geom, assets


def _plate(half: float) -> tuple[str, str, str]:
    """A thin square plate of side 2 half facing +x, its print readable from both sides: the
    mesh's vertices, triangles (outward) and texture coordinates."""
    t, h = _PLATE_HALF_THICKNESS, half
    # Front (+x, seen from +x: right is +y) and back (-x: right is -y), each top-left first.
    points = [(t, -h, h), (t, h, h), (t, h, -h), (t, -h, -h),
              (-t, h, h), (-t, -h, h), (-t, -h, -h), (-t, h, -h)]
    uv = [(0, 0), (1, 0), (1, 1), (0, 1)] * 2
    quads = [(0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 4, 5), (3, 2, 7, 6), (0, 3, 6, 5), (1, 2, 7, 4)]
    corners = [tuple(float(c) for c in p) for p in points]
    triangles = []
    for a, b, c, d in quads:
        for tri in ((a, b, c), (a, c, d)):
            p0, p1, p2 = (corners[i] for i in tri)
            normal = _cross(_sub(p1, p0), _sub(p2, p0))
            centre = tuple(sum(corners[i][j] for i in (a, b, c, d)) / 4 for j in range(3))
            if sum(n * c for n, c in zip(normal, centre, strict=True)) < 0:  # face it outward
                tri = (tri[0], tri[2], tri[1])
            triangles.append(tri)
    return (" ".join(_f(v) for p in corners for v in p),
            " ".join(str(i) for tri in triangles for i in tri),
            " ".join(_f(v) for p in uv for v in p))


def _sub(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(x - y for x, y in zip(a, b, strict=True))


def _cross(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, ...]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _walls(scenario: Scenario) -> str:
    """Four walls around the robot's start and the target's whole path, `_WALL_MARGIN` beyond
    them. They are scenery: nothing collides with them (a wall in the robot's way would be a
    scenario of its own)."""
    from tiltrack.model.kinematics import MOTION_CODES, target_states
    from tiltrack.sim import layout

    sim, tgt = scenario.simulation, scenario.target
    start, motion = layout.target_motion(tgt)
    times = np.linspace(0.0, sim.duration, max(2, int(sim.duration * 10) + 1))
    path = target_states(times, MOTION_CODES[tgt.motion], start, motion,
                         layout.waypoint_table(tgt))
    zs = [scenario.robot.z, *path[:, 2]]
    xs = [scenario.robot.x, *path[:, 0]]
    lo_z, hi_z = min(zs) - _WALL_MARGIN, max(zs) + _WALL_MARGIN
    lo_x, hi_x = min(xs) - _WALL_MARGIN, max(xs) + _WALL_MARGIN
    mid_z, mid_x = (lo_z + hi_z) / 2, (lo_x + hi_x) / 2
    half_z, half_x = (hi_z - lo_z) / 2, (hi_x - lo_x) / 2
    walls = [((hi_z, mid_x), (0.05, half_x)), ((lo_z, mid_x), (0.05, half_x)),
             ((mid_z, hi_x), (half_z, 0.05)), ((mid_z, lo_x), (half_z, 0.05))]
    return "\n".join(
        f'    <geom name="wall_{k}" type="box" pos="{_f(z)} {_f(x)} 1" size="{_f(sz)} {_f(sx)} 1" '
        f'material="wall" contype="0" conaffinity="0"/>'
        for k, ((z, x), (sz, sx)) in enumerate(walls))


def plate_facing(look: str, target: tuple[float, float, float], heading: float,
                 camera: tuple[float, float, float]) -> float:
    """The yaw [rad] of the target's plate: a marker faces its heading, a face turns to the
    camera (as `tiltrack.vision.render.render_frame` draws them).

    Parameters
    ----------
    look : str
        What the scene shows (`tiltrack.detectors.scene_of`): 'marker' or 'face'; the ball
        has no plate (0).
    target : tuple of 3 float
        The target's centre (x, y, z) in the paper's frame [m].
    heading : float
        The target's heading [rad] (the paper's: from +z toward +x).
    camera : tuple of 3 float
        The camera's position (x, y, z) in the paper's frame [m].

    Returns
    -------
    float
        The plate's normal's yaw in MuJoCo's frame (from its x toward its y), which is the
        paper's heading measure.
    """
    if look == "face":
        return math.atan2(camera[0] - target[0], camera[2] - target[2])
    return heading if look == "marker" else 0.0


def target_texture(scenario: Scenario) -> bytes | None:
    """The target plate's texture as PNG bytes (the vision extra), or None for the ball.

    Parameters
    ----------
    scenario : Scenario
        Its `[vision]` detector and marker id choose the print.

    Returns
    -------
    bytes or None
        For `MjModel.from_xml_string(..., assets={TEXTURE_FILE: ...})`, or a file beside the
        model.
    """
    look = scene_of(scenario.vision.detector)
    if look == "ball":
        return None
    import cv2

    from tiltrack.vision.render import face_texture, marker_texture

    image = marker_texture(scenario.vision.marker_id) if look == "marker" else face_texture()
    ok, png = cv2.imencode(".png", image)
    assert ok
    return bytes(png.tobytes())
