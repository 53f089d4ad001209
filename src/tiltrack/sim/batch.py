"""Seeded batches of perturbed trials for robustness studies."""

import dataclasses

import numpy as np

from tiltrack.params import ParameterError, Scenario

__all__ = ["random_trials"]

MAX_DRAWS_PER_TRIAL = 100


def random_trials(base: Scenario, n_trials: int, seed: int, position_spread: float = 0.2,
                  heading_spread: float = 0.2) -> list[Scenario]:
    """Trials of `base` with the robot's initial pose drawn at random (seeded).

    The robot's z and x are drawn uniformly within +-`position_spread` [m] of the base's and its
    heading within +-`heading_spread` [rad]; draws that leave the target out of view are drawn
    again. The same seed gives the same trials.

    Parameters
    ----------
    base : Scenario
        The scenario to perturb.
    n_trials : int
        Number of trials (>= 1).
    seed : int
        Seed of the `numpy.random.SeedSequence`.
    position_spread, heading_spread : float
        Half-widths of the uniform draws [m], [rad].

    Returns
    -------
    list of Scenario
    """
    if n_trials < 1:
        raise ParameterError(f"batch.trials: must be >= 1 (got {n_trials})")
    for name, value in (("position_spread", position_spread), ("heading_spread", heading_spread)):
        if not (np.isfinite(value) and value >= 0):
            raise ParameterError(f"batch.{name}: must be a finite number >= 0 (got {value!r})")
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    trials = []
    robot = base.robot
    for _ in range(n_trials):
        for _attempt in range(MAX_DRAWS_PER_TRIAL):
            dz, dx = rng.uniform(-position_spread, position_spread, size=2)
            dth = rng.uniform(-heading_spread, heading_spread)
            moved = dataclasses.replace(robot, z=robot.z + dz, x=robot.x + dx,
                                        theta=robot.theta + dth)
            try:
                trials.append(dataclasses.replace(base, robot=moved))
                break
            except ParameterError:
                continue
        else:
            raise ParameterError("batch: the spreads leave the target out of view too often; "
                                 "reduce position_spread or heading_spread")
    return trials
