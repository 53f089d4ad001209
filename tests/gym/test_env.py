"""``tiltrack/Track-v0``: Gymnasium's own checker, its seeding, the vector environment against
single ones, the paper's law through it against `tiltrack run`'s trace, and its spaces."""

import re

import numpy as np
import pytest

from tests.conftest import require_extra

gymnasium = require_extra("gymnasium")

import tiltrack.gym  # noqa: E402
from tiltrack.gym import PaperPolicy, TrackEnv  # noqa: E402
from tiltrack.params import ParameterError  # noqa: E402
from tiltrack.scenario import builtin_names, load_builtin  # noqa: E402
from tiltrack.sim.engine import simulate  # noqa: E402
from tiltrack.sim.layout import TRACE_COLUMNS  # noqa: E402


def _without_vision() -> list[str]:
    return [n for n in builtin_names() if load_builtin(n).vision.detector == "none"
            and load_builtin(n).world.engine == "kinematic"
            and load_builtin(n).simulation.hold == "zoh"]


@pytest.mark.parametrize("name", _without_vision())
def test_gymnasiums_checker_passes_on_every_built_in_scenario(name: str) -> None:
    # Its warnings are errors here (pytest's filterwarnings): a space, a seed or a step's
    # return that Gymnasium would warn of fails.
    from gymnasium.utils.env_checker import check_env

    check_env(gymnasium.make("tiltrack/Track-v0", scenario=name).unwrapped, skip_render_check=True)


def test_it_is_made_by_name_with_or_without_the_import() -> None:
    env = gymnasium.make("tiltrack.gym:tiltrack/Track-v0", scenario="noisy")
    assert isinstance(env.unwrapped, TrackEnv)
    vector = gymnasium.make_vec("tiltrack/Track-v0", num_envs=3, scenario="noisy")
    assert isinstance(vector, tiltrack.gym.TrackVectorEnv) and vector.num_envs == 3


def _rollout(env: object, seed: int, actions: np.ndarray) -> list[np.ndarray]:
    obs, _ = env.reset(seed=seed)  # type: ignore[attr-defined]
    out = [obs]
    for a in actions:
        obs, reward, terminated, truncated, _ = env.step(a)  # type: ignore[attr-defined]
        out.append(np.append(obs, [reward, terminated, truncated]))
        if terminated or truncated:
            obs, _ = env.reset()  # type: ignore[attr-defined]
            out.append(obs)
    return out


def test_the_same_seed_gives_the_same_trajectory_and_another_seed_another() -> None:
    actions = np.random.default_rng(1).uniform(-1, 1, (600, 3))
    first = _rollout(TrackEnv("noisy"), 7, actions)
    again = _rollout(TrackEnv("noisy"), 7, actions)
    other = _rollout(TrackEnv("noisy"), 8, actions)
    assert len(first) == len(again) and all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))
    assert not all(np.array_equal(a, b) for a, b in zip(first, other, strict=False))
    assert sum(len(r) == 8 for r in first) > 2  # episodes ended and the trial started again


def test_the_vector_environments_trial_i_is_a_single_one_seeded_as_trial_i() -> None:
    # Episodes end at different steps (random actions lose the target): each trial resets on
    # the step after its end (next-step autoreset) and goes on as the single one does.
    n, steps, seed = 4, 400, 20
    actions = np.random.default_rng(2).uniform(-1, 1, (steps, n, 3))
    vector = gymnasium.make_vec("tiltrack/Track-v0", num_envs=n, scenario="noisy")
    obs, _ = vector.reset(seed=seed)
    trace = [[obs[i]] for i in range(n)]
    ended, resets = np.zeros(n, bool), 0
    for a in actions:
        obs, reward, terminated, truncated, _ = vector.step(a)
        for i in range(n):
            if ended[i]:
                trace[i].append(obs[i])  # the autoreset's first observation
            else:
                trace[i].append(np.append(obs[i], [reward[i], terminated[i], truncated[i]]))
        ended = terminated | truncated
        resets += int(ended.sum())
    assert resets >= n  # episodes ended, each trial's on steps of its own
    for i in range(n):
        single = TrackEnv("noisy")
        obs, _ = single.reset(seed=seed + i)
        mine = [obs]
        k = 0
        done = False
        while len(mine) < len(trace[i]):
            if done:
                obs, _ = single.reset()
                mine.append(obs)
                done = False
                k += 1  # the vector step whose action the autoreset ignored
                continue
            obs, reward, terminated, truncated, _ = single.step(actions[k, i])
            mine.append(np.append(obs, [reward, terminated, truncated]))
            done = terminated or truncated
            k += 1
        assert all(np.array_equal(a, b) for a, b in zip(mine, trace[i], strict=True)), i


COMPARED = ("robot_z", "robot_x", "robot_theta", "tilt", "x_i", "y_i", "d_x", "v", "w", "w_t")


@pytest.mark.parametrize(("name", "kind"), [("paper", None), ("noisy", None), ("lost", None),
                                            ("noisy", "learned")])
def test_the_papers_law_through_the_environment_is_tiltrack_run(name: str,
                                                                 kind: str | None) -> None:
    # PaperPolicy runs the onboard controller's own step on what the step's info carries; the
    # environment is the simulator: the same trace as `simulate` (what `tiltrack run` runs),
    # trial 0, to 1e-9. The learned controller runs through it alike.
    import dataclasses

    scenario = load_builtin(name)
    env = TrackEnv(scenario, speed_limits=(50.0, 50.0))  # (no command of the law is clipped)
    policy = PaperPolicy(env, kind)
    if kind is not None:
        scenario = dataclasses.replace(scenario, controller=dataclasses.replace(
            scenario.controller, kind=kind))
    obs, info = env.reset(seed=0)
    rows, state = [], env.trials.loop.world_state
    while True:
        action = policy(obs, info)
        assert np.all(np.abs(action) <= 1.0)  # (at the wheel limit exactly, on `lost`)
        w = state[0]
        assert policy.last is not None
        rows.append([w["rz"], w["rx"], w["th"], w["phi"], *info["true_features"],
                     *policy.last["command"]])
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert truncated and not terminated
    trace = simulate(scenario).trace
    expected = np.stack([trace[:, TRACE_COLUMNS.index(c)] for c in COMPARED], axis=1)
    assert len(rows) == len(expected) == scenario.simulation.n_steps
    np.testing.assert_allclose(np.array(rows), expected, rtol=0, atol=1e-9)


def test_no_observation_leaves_its_space_and_actions_are_clipped_or_refused() -> None:
    env = TrackEnv("noisy", action="wheels")
    rng = np.random.default_rng(3)
    obs, _ = env.reset(seed=0)
    space = env.observation_space
    for k in range(10_000):
        # Actions up to three times the bounds: clipped to the space.
        action = rng.uniform(-3, 3, 3)
        obs, reward, terminated, truncated, _ = env.step(action)
        assert space.contains(obs), (k, obs)
        assert np.isfinite(reward)
        if terminated or truncated:
            obs, _ = env.reset()
    # An action beyond the space is the one clipped to it.
    for big, clipped in (([5.0, -7.0, 2.0], [1.0, -1.0, 1.0]),):
        a, b = TrackEnv("noisy"), TrackEnv("noisy")
        a.reset(seed=4)
        b.reset(seed=4)
        assert np.array_equal(a.step(np.array(big))[0], b.step(np.array(clipped))[0])
    with pytest.raises(ValueError, match="an action must be finite"):
        env.step(np.array([np.nan, 0.0, 0.0]))


def test_it_renders_its_camera_and_the_target_is_where_the_truth_projects_it() -> None:
    # Gymnasium's checker with the render check, then an oracle: the blob detector on the
    # rendered frame finds the ball at the true features (the scene a run through pixels
    # renders, `tiltrack.vision`), step after step under the paper's law.
    require_extra("cv2")
    from gymnasium.utils.env_checker import check_env

    from tiltrack.vision.detect import features_from_detection, make_detector

    env = gymnasium.make("tiltrack/Track-v0", scenario="paper", render_mode="rgb_array").unwrapped
    check_env(env)
    assert env.metadata["render_fps"] == 30
    scenario = env.trials.scenario
    cam = scenario.camera
    detector = make_detector("blob", cam, scenario.vision)
    policy = PaperPolicy(env)
    obs, info = env.reset(seed=0)
    for k in range(90):
        if k % 30 == 0:
            frame = env.render()
            assert frame.shape == (cam.image_height, cam.image_width, 3)
            assert frame.dtype == np.uint8
            found = detector.detect(np.ascontiguousarray(frame[:, :, ::-1]))  # (it reads BGR)
            assert found is not None
            seen = features_from_detection(found, cam.cx, cam.cy)
            np.testing.assert_allclose(seen, info["true_features"], atol=1.5)
        obs, _, _, _, info = env.step(policy(obs, info))
    assert TrackEnv("paper").render() is None  # (no render mode: nothing)


def test_through_a_camera_it_passes_the_checker_and_is_tiltrack_run_through_pixels() -> None:
    # The face scenario sees through its rendered camera and the face detector: Gymnasium's
    # checker (render check included) and then the paper's law through the environment, which
    # is `simulate` through the same camera (trial 0's scene): the same trace to 1e-9 over 5 s.
    import dataclasses

    require_extra("cv2")
    from gymnasium.utils.env_checker import check_env

    check_env(gymnasium.make("tiltrack/Track-v0", scenario="face",
                             render_mode="rgb_array").unwrapped)
    scenario = load_builtin("face")
    scenario = dataclasses.replace(scenario, simulation=dataclasses.replace(
        scenario.simulation, duration=5.0))
    env = TrackEnv(scenario, speed_limits=(50.0, 50.0))
    policy = PaperPolicy(env)
    obs, info = env.reset(seed=0)
    rows, seen, state = [], [], env.trials.loop.world_state
    while True:
        action = policy(obs, info)
        w = state[0]
        assert policy.last is not None
        rows.append([w["rz"], w["rx"], w["th"], w["phi"], *info["true_features"],
                     *policy.last["command"]])
        seen.append(info["valid"])
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert truncated and not terminated
    assert np.mean(seen) > 0.9  # (the detector found the face: the trace is not the blind one)
    trace = simulate(scenario).trace
    expected = np.stack([trace[:, TRACE_COLUMNS.index(c)] for c in COMPARED], axis=1)
    assert len(rows) == len(expected) == scenario.simulation.n_steps
    np.testing.assert_allclose(np.array(rows), expected, rtol=0, atol=1e-9)


def _in_mujoco() -> object:
    import dataclasses

    from tiltrack.params import World

    return dataclasses.replace(load_builtin("noisy"), world=World(engine="mujoco"))


@pytest.mark.parametrize(("kwargs", "says"), [
    ({"action": "joystick"}, "gym.action: must be one of unicycle, wheels (got 'joystick')"),
    ({"effort_weight": -1.0}, "gym.effort_weight: must be a finite number >= 0"),
    ({"scenario": _in_mujoco()}, "gym.scenario: world.engine must be 'kinematic' (got 'mujoco')"),
    ({"render_mode": "human"}, "gym.render_mode: must be None or 'rgb_array' (got 'human')"),
    ({"scenario": "nosiy"}, "scenario: 'nosiy' is neither a built-in scenario (did you mean "
                            "'noisy'?) nor a file"),  # (as the command line says it)
])
def test_bad_arguments_are_refused_in_one_line(kwargs: dict[str, object], says: str) -> None:
    with pytest.raises(ParameterError, match=re.escape(says)):
        TrackEnv(**{"scenario": "noisy", **kwargs})  # type: ignore[arg-type]


def test_the_vector_environment_refuses_a_camera_and_a_wrong_seed_list_in_one_line() -> None:
    with pytest.raises(ParameterError, match=r"gym\.scenario: the vector environment runs "
                                             r"without a camera detector"):
        gymnasium.make_vec("tiltrack/Track-v0", num_envs=2, scenario="face")
    vector = tiltrack.gym.TrackVectorEnv(3, "noisy")
    with pytest.raises(ParameterError, match=r"gym.seed: must be one seed a trial, 3 \(got 2\)"):
        vector.reset(seed=[1, 2])
