"""Every built-in scenario reproduces its golden traces (tests/regression/golden.py) to 1e-9.

The traces were recorded from the code before the loop is ported (issue "One loop,
compiled"); a port must give the same numbers, except where a difference is a named fix.
"""

import numpy as np
import pytest

from tests.conftest import require_extra
from tests.regression.golden import GOLDEN_COLUMNS, PATH, TRIALS, golden_batch
from tiltrack.scenario import builtin_names, load_builtin
from tiltrack.sim.layout import TRACE_COLUMNS


@pytest.fixture(scope="module")
def golden() -> dict[str, np.ndarray]:
    with np.load(PATH) as data:
        return {name: data[name] for name in data.files}


def test_every_built_in_scenario_has_golden_traces(golden: dict[str, np.ndarray]) -> None:
    assert set(golden) == set(builtin_names())
    for name, traces in golden.items():
        assert traces.shape[2] == len(GOLDEN_COLUMNS), name
    assert TRACE_COLUMNS[:len(GOLDEN_COLUMNS)] == GOLDEN_COLUMNS  # only appended since
    # The trials of a batch draw their faults apart: the golden traces hold several draws.
    noisy = golden["noisy"]
    assert noisy.shape[0] == TRIALS
    assert not np.allclose(noisy[0], noisy[1])


@pytest.mark.parametrize("name", builtin_names())
def test_the_loop_reproduces_the_golden_traces(golden: dict[str, np.ndarray], name: str) -> None:
    if load_builtin(name).vision.detector != "none":
        require_extra("cv2")
    np.testing.assert_allclose(golden_batch(name), golden[name], rtol=1e-9, atol=1e-9,
                               equal_nan=True, err_msg=name)
