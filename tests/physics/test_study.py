"""The physics study of `tiltrack robustness` on a small grid: slower wheels and a slippery
floor track worse, and fast wheels on a gripping floor come close to the kinematic world."""

from typing import Any

import numpy as np
import pytest

from tests.conftest import require_extra


@pytest.fixture(scope="module")
def study() -> Any:
    require_extra("mujoco")
    from tiltrack.experiments.physics import physics_study

    return physics_study(time_constants=(0.02, 0.32), frictions=(0.05, 1.0))


def test_slow_wheels_and_a_slippery_floor_track_worse(study: Any) -> None:
    rms, lost = study.rms_px, study.time_lost_s  # (frictions, time constants)
    assert np.all(rms[:, 1] > 1.3 * rms[:, 0])  # 0.32 s against 0.02 s
    assert rms[0, 0] > 1.1 * rms[1, 0]  # friction 0.05 against 1
    assert np.all(lost[:, 1] >= lost[:, 0]) and np.all(lost > 0)  # `lost` loses it anyway
    # Fast wheels, a gripping floor: within 5 % of the kinematic world, never better than it.
    assert study.kinematic_rms_px <= rms[1, 0] <= 1.05 * study.kinematic_rms_px
    assert study.metrics["paper"]["path_gap_max_m"] < 0.01


def test_the_study_draws_its_figure(study: Any) -> None:
    from tiltrack.plotting import physics_figure

    fig = physics_figure(study)
    assert len(fig.axes) == 4
