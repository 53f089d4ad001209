"""``tiltrack/Track-v0``: a differential-drive robot with a tilt camera keeps a target centred at
its desired size, in the project's own loop (`tiltrack.sim.loop`): the same truth, sensing
faults, latency, limits and quantization as `tiltrack run`, the agent's commands in place of the
onboard controller's.

Spaces (float64 `Box`es, every bound finite):

- **observation** (8,): the features the controller is delivered, (x_i, y_i, d_x) [px] (the last
  delivered detection, zeros before the first; clipped to +-the image's width and height, d_x to
  [0, width]; with a scenario's [vision] detector, a single environment's are the detections of
  its rendered camera, as `tiltrack run` sees through pixels); the tilt phi [rad] (within the
  tilt joint's range); the odometry's rates over the last period, v [m/s] and w [rad/s] from
  the wheel speeds applied through the nominal wheel base, and the tilt rate commanded [rad/s]
  (each within the action's scale); and 1.0 where a detection arrived this step, else 0.0.
- **action** (3,) in [-1, 1]: ``action="unicycle"`` (the default) is (v, w, w_t) over
  (v_max, 2 v_max / b, tilt_rate_max); ``action="wheels"`` is (right, left, w_t) over (v_max,
  v_max, tilt_rate_max), b the nominal wheel base. v_max and tilt_rate_max are the scenario's
  limits, or `speed_limits` where it has none (by default the suite's robot's). An action outside
  the space is clipped to it; a NaN or infinite one is refused (ValueError). The robot's own
  limits, acceleration and quantization then apply as in every run.

**Reward** each step: ``-(error_weight * e + effort_weight * |a|^2)``, e the sum over the three
features of ((X_f - X) / (image width / 2))^2 with the true features X (3.0 where the target is
behind the camera) and a the action as given (normalised). **terminated** when no detection has
been delivered for longer than the scenario's ``loss.timeout + loss.stop_time`` (where the
onboard controller would have stopped); **truncated** after the scenario's duration.

**info**: ``mode`` (the supervisor's mode name of the step, "tracking" under an agent),
``true_features``, and what the onboard controller would read: ``time``, ``features`` (as
delivered, float64), ``valid``, ``capture_time``, ``capture_pose``, ``odometry``, ``tilt`` and
``true_velocity``.

Seeding: trial number m draws its faults from the seed sequence (the scenario's seed, m).
``reset(seed=s)`` runs trial s; a reset without a seed draws the next number from the
environment's generator. The vector environment's trial i is a single environment seeded s + i,
and it resets each finished trial on the next step (Gymnasium's next-step autoreset).
"""

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiltrack.control.modes import MODE_NAMES, MODE_TRACKING, STATUS_OK
from tiltrack.experiments.suite import ROBOT_LIMITS
from tiltrack.params import ParameterError, Scenario
from tiltrack.scenario import resolve_scenario

__all__ = ["ACTIONS", "DEFAULT_SPEED_LIMITS", "ENV_ID", "TrackEnv", "TrackVectorEnv"]

ENV_ID = "tiltrack/Track-v0"
ACTIONS = ("unicycle", "wheels")
"""The action spaces a constructor may choose."""
DEFAULT_SPEED_LIMITS = (ROBOT_LIMITS["max_wheel_speed"], ROBOT_LIMITS["max_tilt_rate"])
"""(v_max [m/s], tilt_rate_max [rad/s]) that scale the actions where a scenario sets no limit:
the suite's robot's (`tiltrack.experiments.suite.ROBOT_LIMITS`)."""
_MODE_NAMES = np.array(MODE_NAMES)
_BEHIND = 3.0  # the error cost of a step with the target behind the camera
_OBS = 8


def _scenario(scenario: "str | Path | Scenario") -> Scenario:
    """A Scenario as it is, else a built-in name or a file (`tiltrack.scenario.resolve_scenario`,
    as the command line reads one)."""
    return scenario if isinstance(scenario, Scenario) else resolve_scenario(str(scenario))


class _Trials:
    """N trials of one scenario in one `ClosedLoop`, each at its own step, commanded from
    outside: the whole environment, for one robot or many."""

    def __init__(self, scenario: Scenario, n: int, action: str,
                 speed_limits: tuple[float, float] | None, error_weight: float,
                 effort_weight: float) -> None:
        from tiltrack.sim.loop import ClosedLoop

        if action not in ACTIONS:
            raise ParameterError(f"gym.action: must be one of {', '.join(ACTIONS)} "
                                 f"(got {action!r})")
        for name, weight in (("error_weight", error_weight), ("effort_weight", effort_weight)):
            if not (math.isfinite(weight) and weight >= 0.0):
                raise ParameterError(f"gym.{name}: must be a finite number >= 0 (got {weight!r})")
        if scenario.world.engine != "kinematic":
            raise ParameterError(f"gym.scenario: world.engine must be 'kinematic' (got "
                                 f"{scenario.world.engine!r})")
        self.sees = scenario.vision.detector != "none"
        if self.sees and n > 1:
            raise ParameterError("gym.scenario: the vector environment runs without a camera "
                                 "detector ([vision] detector = 'none'); a single one sees "
                                 "through it")
        if scenario.simulation.hold != "zoh":
            raise ParameterError("gym.scenario: simulation.hold must be 'zoh' (an agent's "
                                 "command is held over the period)")
        self.scenario, self.n, self.action = scenario, n, action
        self.error_weight, self.effort_weight = float(error_weight), float(effort_weight)
        act, cam = scenario.actuators, scenario.camera
        limits = DEFAULT_SPEED_LIMITS if speed_limits is None else speed_limits
        v_max = act.max_wheel_speed if math.isfinite(act.max_wheel_speed) else limits[0]
        tilt_max = act.max_tilt_rate if math.isfinite(act.max_tilt_rate) else limits[1]
        if not (v_max > 0 and tilt_max > 0 and math.isfinite(v_max) and math.isfinite(tilt_max)):
            raise ParameterError(f"gym.speed_limits: must be two finite numbers > 0 "
                                 f"(got {speed_limits!r})")
        self.base = scenario.nominal.resolve(cam, scenario.robot, scenario.target)["wheel_base"]
        w_max = 2.0 * v_max / self.base
        self.scale = (np.array([v_max, w_max, tilt_max]) if action == "unicycle"
                      else np.array([v_max, v_max, tilt_max]))
        self.desired = np.array(scenario.controller.desired)
        self.half_width = cam.image_width / 2.0
        self.low = np.array([-cam.image_width, -cam.image_height, 0.0, act.tilt_min,
                             -v_max, -w_max, -tilt_max, 0.0])
        self.high = np.array([cam.image_width, cam.image_height, cam.image_width, act.tilt_max,
                              v_max, w_max, tilt_max, 1.0])
        self.unseen_limit = scenario.loss.timeout + scenario.loss.stop_time
        self.dt = scenario.simulation.dt
        self.n_steps = scenario.simulation.n_steps
        self.loop = ClosedLoop([scenario] * n, None)
        self.ks = np.zeros(n, np.int64)
        self.unseen = np.zeros(n)
        self.last = np.zeros((n, 3))  # the last delivered features
        self.obs = np.zeros((n, _OBS))
        self.cameras: dict[int, Any] = {}  # the trial's, where the scenario has a detector
        if self.sees:
            self._camera_for(0)  # (its extra checked here, not at the first reset)

    def start(self, rows: list[int], numbers: list[int]) -> None:
        """Trials `rows` from their start, each as trial `numbers[j]` of the seed (a camera
        too: its scene's seed, as `tiltrack run` draws trial number m's)."""
        self.loop.restart(rows, self.scenario, numbers)
        self.ks[rows], self.unseen[rows] = 0, 0.0
        self.last[rows] = 0.0
        if self.sees:
            self._camera_for(numbers[0])

    def _camera_for(self, number: int) -> None:
        """The trial's camera as trial `number` of a run through pixels (its scene's seed),
        new: its state starts again with the episode."""
        from tiltrack.sim.loop import trial_camera

        self.cameras = {0: trial_camera(self.scenario, number)}

    def observe(self) -> None:
        """Every trial's first half of its current step, and its observation."""
        self.loop.observe_at(self.ks, self.cameras)
        ws = self.loop.world_state
        seen = ws["delivered"]
        self.last[seen] = ws["z"][seen]
        self.unseen = np.where(seen, 0.0, self.unseen + self.dt)
        obs = self.obs
        obs[:, 0:3] = self.last
        obs[:, 3] = ws["phi"]
        applied = ws["applied"]
        obs[:, 4] = 0.5 * (applied[:, 0] + applied[:, 1])
        obs[:, 5] = (applied[:, 0] - applied[:, 1]) / self.base
        obs[:, 6] = self.loop.output["command"][:, 2]
        obs[:, 7] = seen
        np.clip(obs, self.low, self.high, out=obs)

    def act(self, action: NDArray[np.float64], active: NDArray[np.bool_]
            ) -> NDArray[np.float64]:
        """Every active trial's command from its action, the second half of its step, and
        its reward (the cost of the step's truth and its action)."""
        a = np.asarray(action, np.float64).reshape(self.n, 3)
        if not np.all(np.isfinite(a)):
            raise ValueError("tiltrack/Track-v0: an action must be finite (got NaN or inf)")
        a = np.clip(a, -1.0, 1.0)
        command = a * self.scale
        if self.action == "wheels":
            right, left = command[:, 0], command[:, 1]
            command = np.stack([0.5 * (right + left), (right - left) / self.base,
                                command[:, 2]], axis=1)
        out = self.loop.output
        out["command"] = command
        out["status"], out["mode"] = STATUS_OK, MODE_TRACKING
        ws = self.loop.world_state
        error = (self.desired - ws["true_f"]) / self.half_width
        cost = np.sum(error * error, axis=1)
        cost = np.where(np.isfinite(cost), cost, _BEHIND)
        reward = -(self.error_weight * cost + self.effort_weight * np.sum(a * a, axis=1))
        self.loop.act_at(self.ks, active)
        self.ks[active] += 1
        return np.where(active, reward, 0.0)

    def ended(self) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """(terminated, truncated) of each trial after its step."""
        truncated = self.ks >= self.n_steps
        return (self.unseen > self.unseen_limit) & ~truncated, truncated

    def info(self) -> dict[str, Any]:
        """What the onboard controller would read, the truth and the mode, trial by trial."""
        ws, out = self.loop.world_state, self.loop.output
        return {"time": self.ks * self.dt,
                "mode": _MODE_NAMES[out["mode"]],
                "true_features": ws["true_f"].copy(), "features": ws["z"].copy(),
                "valid": ws["delivered"].copy(), "capture_time": ws["t_cap"].copy(),
                "capture_pose": ws["cap_pose"].copy(),
                "odometry": np.stack([ws["oz"], ws["ox"], ws["oth"]], axis=1),
                "tilt": ws["phi"].copy(), "true_velocity": ws["target"][:, 3:6].copy()}


def _spaces(trials: _Trials) -> tuple[Any, Any]:
    from gymnasium import spaces

    observation = spaces.Box(trials.low, trials.high, dtype=np.float64)
    action = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float64)
    return observation, action


def _env_base() -> Any:
    import gymnasium

    return gymnasium.Env


class TrackEnv(_env_base()):  # type: ignore[misc]
    """One robot tracking its target (``tiltrack/Track-v0``; the module's docstring has the
    spaces, the reward and the episode).

    Parameters
    ----------
    scenario : str, Path or Scenario
        A built-in name, a scenario file or a Scenario (the kinematic world, the zero-order
        hold). With a camera detector ([vision], the vision extra) the trial sees through
        pixels, as `tiltrack run` runs it: the detections of its rendered camera.
    action : str
        'unicycle' (v, w, w_t) or 'wheels' (right, left, w_t).
    speed_limits : tuple of 2 float, optional
        (v_max, tilt_rate_max) that scale the actions where the scenario sets no limit.
    error_weight, effort_weight : float
        The reward's weights, >= 0.
    render_mode : str, optional
        None, or 'rgb_array': `render` gives the robot's camera frame (the vision extra), the
        scene a run through pixels renders for the scenario's detector (the ball without one),
        from the true state of the step.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"]}  # noqa: RUF012 (Env's own field)

    def __init__(self, scenario: "str | Path | Scenario" = "paper", action: str = "unicycle",
                 speed_limits: tuple[float, float] | None = None, error_weight: float = 1.0,
                 effort_weight: float = 0.01, render_mode: str | None = None) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ParameterError(f"gym.render_mode: must be None or 'rgb_array' "
                                 f"(got {render_mode!r})")
        self.render_mode = render_mode
        self.trials = _Trials(_scenario(scenario), 1, action, speed_limits,
                              error_weight, effort_weight)
        self.observation_space, self.action_space = _spaces(self.trials)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.trials.dt)}
        self._started = False
        self._camera: Any = None  # the episode's (its trial's scene), made at the first render
        self._number, self._reset_once = 0, False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[NDArray[np.float64], dict[str, Any]]:
        super().reset(seed=seed)
        number = seed if seed is not None else int(self.np_random.integers(2**31))
        self.trials.start([0], [number])
        self._number, self._camera, self._reset_once = number, None, True
        self.trials.observe()
        self._started = True
        return self.trials.obs[0].copy(), _one(self.trials.info())

    def step(self, action: NDArray[np.float64]
             ) -> tuple[NDArray[np.float64], float, bool, bool, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("tiltrack/Track-v0: reset() before step()")
        reward = self.trials.act(np.asarray(action).reshape(1, 3), np.ones(1, np.bool_))
        terminated, truncated = self.trials.ended()
        self._started = not (terminated[0] or truncated[0])  # (else the next step needs a reset)
        self.trials.observe()
        return (self.trials.obs[0].copy(), float(reward[0]), bool(terminated[0]),
                bool(truncated[0]), _one(self.trials.info()))

    def render(self) -> NDArray[np.uint8] | None:
        """The camera's frame at this step (RGB, (height, width, 3), uint8) with render_mode
        'rgb_array'; None without a render mode.

        Raises
        ------
        RuntimeError
            Before `reset`.
        """
        if self.render_mode is None:
            return None
        if not self._reset_once:
            raise RuntimeError("tiltrack/Track-v0: reset() before render()")
        if self._camera is None:
            try:
                from tiltrack.vision.camera import rendered_camera
            except ImportError as exc:
                from tiltrack.extras import install_hint

                raise RuntimeError(f"tiltrack/Track-v0: rendering needs the vision extra "
                                   f"({install_hint('vision')})") from exc
            self._camera = self.trials.cameras.get(0) or rendered_camera(self.trials.scenario,
                                                                          self._number)
        ws = self.trials.loop.world_state[0]
        k = int(self.trials.ks[0])
        bgr = self._camera.frame(k * self.trials.dt, k,
                                 (float(ws["rz"]), float(ws["rx"]), float(ws["th"]),
                                  float(ws["phi"])), ws["target"])
        rgb: NDArray[np.uint8] = np.ascontiguousarray(bgr[:, :, ::-1])
        return rgb


def _one(info: dict[str, Any]) -> dict[str, Any]:
    """A single environment's info: trial 0's entries."""
    return {key: (value[0].item() if value[0].ndim == 0 else value[0].copy())
            for key, value in info.items()}


def _vector_base() -> Any:
    from gymnasium.vector import VectorEnv

    return VectorEnv


class TrackVectorEnv(_vector_base()):  # type: ignore[misc]
    """N robots, each its own trial, stepped together in one compiled call a half-step
    (``gymnasium.make_vec("tiltrack/Track-v0", num_envs=N)``): not N Python environments.

    Parameters
    ----------
    num_envs : int
        Trials, >= 1.
    scenario, action, speed_limits, error_weight, effort_weight
        As `TrackEnv`'s.
    render_mode : str, optional
        Not supported (None).
    """

    def __init__(self, num_envs: int = 1, scenario: "str | Path | Scenario" = "paper",
                 action: str = "unicycle", speed_limits: tuple[float, float] | None = None,
                 error_weight: float = 1.0, effort_weight: float = 0.01,
                 render_mode: str | None = None) -> None:
        from gymnasium.vector import AutoresetMode
        from gymnasium.vector.utils import batch_space

        if not (isinstance(num_envs, int) and 1 <= num_envs <= 1_000_000):
            raise ParameterError(f"gym.num_envs: must be an integer in [1, 1000000] "
                                 f"(got {num_envs!r})")
        if render_mode is not None:
            raise ParameterError("gym.render_mode: the vector environment renders nothing")
        self.num_envs = num_envs
        self.trials = _Trials(_scenario(scenario), num_envs, action, speed_limits,
                              error_weight, effort_weight)
        self.single_observation_space, self.single_action_space = _spaces(self.trials)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP,
                         "render_fps": round(1.0 / self.trials.dt)}
        self.render_mode = None
        self._generators: list[np.random.Generator] = []
        self._ended = np.zeros(num_envs, np.bool_)

    def reset(self, *, seed: int | list[int] | None = None,
              options: dict[str, Any] | None = None
              ) -> tuple[NDArray[np.float64], dict[str, Any]]:
        from gymnasium.utils import seeding

        n = self.num_envs
        if seed is None:
            seeds = [int(s) for s in np.random.SeedSequence().generate_state(n)]
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(n)]
        else:
            seeds = [int(s) for s in seed]
            if len(seeds) != n:
                raise ParameterError(f"gym.seed: must be one seed a trial, {n} (got "
                                     f"{len(seeds)})")
        # Each trial's generator is the one a single environment reset with its seed has:
        # the numbers of its later episodes follow from it alike.
        self._generators = [seeding.np_random(s)[0] for s in seeds]
        self.trials.start(list(range(n)), seeds)
        self._ended[:] = False
        self.trials.observe()
        return self.trials.obs.copy(), _vector_info(self.trials.info())

    def step(self, actions: NDArray[np.float64]
             ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_],
                        NDArray[np.bool_], dict[str, Any]]:
        if not self._generators:
            raise RuntimeError("tiltrack/Track-v0: reset() before step()")
        ended = self._ended.copy()
        reward = self.trials.act(actions, ~ended)
        terminated, truncated = self.trials.ended()
        terminated &= ~ended
        truncated &= ~ended
        rows = [int(i) for i in np.flatnonzero(ended)]  # the next-step autoreset
        if rows:
            self.trials.start(rows, [int(self._generators[i].integers(2**31)) for i in rows])
        self._ended = terminated | truncated
        self.trials.observe()
        return (self.trials.obs.copy(), reward, terminated, truncated,
                _vector_info(self.trials.info()))


def _vector_info(info: dict[str, Any]) -> dict[str, Any]:
    """Gymnasium's vector info: each entry for every trial, with its mask."""
    out = dict(info)
    for key, value in info.items():
        out[f"_{key}"] = np.ones(len(value), np.bool_)
    return out
