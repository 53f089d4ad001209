"""Shared fixtures. Hypothesis runs derandomized, so every run draws the same examples."""

import dataclasses

import pytest
from hypothesis import settings

from tiltrack.params import Scenario
from tiltrack.scenario import load_builtin

settings.register_profile("tiltrack", derandomize=True, deadline=None, max_examples=200,
                          print_blob=True)
settings.load_profile("tiltrack")


@pytest.fixture(scope="session")
def paper() -> Scenario:
    """The paper's scenario (Table I)."""
    return load_builtin("paper")


def with_simulation(scenario: Scenario, **changes: object) -> Scenario:
    """A copy of `scenario` with some [simulation] settings changed."""
    return dataclasses.replace(scenario,
                               simulation=dataclasses.replace(scenario.simulation, **changes))


@pytest.fixture(scope="session")
def paper_zoh_40s(paper: Scenario):  # type: ignore[no-untyped-def]
    from tiltrack.sim import simulate

    return simulate(with_simulation(paper, duration=40.0))
