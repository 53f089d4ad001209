"""Shared fixtures. Hypothesis runs derandomized, so every run draws the same examples."""

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

# MuJoCo picks its OpenGL backend when first imported: offscreen on Mesa, as tiltrack.physics
# sets it, whichever test imports mujoco first.
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest
from hypothesis import settings

from tiltrack.params import Scenario
from tiltrack.scenario import load_builtin

settings.register_profile("tiltrack", derandomize=True, deadline=None, max_examples=200,
                          print_blob=True)
settings.load_profile("tiltrack")


def pytest_sessionstart(session: pytest.Session) -> None:
    """Under pytest-xdist, before the workers start: compile the kernels into the cache, one
    process per group side by side (tests/kernels.py), so no worker compiles them again."""
    config = session.config
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    from tests.kernels import GROUPS

    root = Path(__file__).resolve().parents[1]
    running = [subprocess.Popen([sys.executable, "-m", "tests.kernels", group], cwd=root)
               for group in GROUPS]
    failed = [group for group, p in zip(GROUPS, running, strict=True) if p.wait() != 0]
    assert not failed, f"compiling the kernels failed: {failed}"


@pytest.fixture(scope="session")
def paper() -> Scenario:
    """The paper's scenario (Table I)."""
    return load_builtin("paper")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The tests marked long first (a stable sort): the workers then share out the rest around
    them, and none is left to run alone at the end."""
    items.sort(key=lambda item: item.get_closest_marker("long") is None)


def with_simulation(scenario: Scenario, **changes: object) -> Scenario:
    """A copy of `scenario` with some [simulation] settings changed."""
    return dataclasses.replace(scenario,
                               simulation=dataclasses.replace(scenario.simulation, **changes))


@pytest.fixture(scope="session")
def paper_zoh_40s(paper: Scenario):  # type: ignore[no-untyped-def]
    from tiltrack.sim import simulate

    return simulate(with_simulation(paper, duration=40.0))


def require_extra(module: str):  # type: ignore[no-untyped-def]
    """Import an optional extra's module, or skip the tests that need it when it is absent.

    `make test` (and so CI) installs every extra and sets TILTRACK_REQUIRE_EXTRAS=1: there a
    missing module fails the run instead of skipping.
    """
    import importlib

    if _extras_required():
        return importlib.import_module(module)
    return pytest.importorskip(module)


def _extras_required() -> bool:
    """Whether a missing extra fails the run (`make test`, CI) rather than skipping."""
    import os

    return os.environ.get("TILTRACK_REQUIRE_EXTRAS") == "1"


def has_extra(module: str) -> bool:
    """Whether an optional extra's module is there, for a test that checks more with it; where
    the extras are required (TILTRACK_REQUIRE_EXTRAS=1) its absence fails the test."""
    import importlib

    try:
        importlib.import_module(module)
    except ImportError:
        if _extras_required():
            raise
        return False
    return True
