"""Every public function of the math and simulation API documents each of its arguments
(numpydoc 'Parameters'), as python-control does."""

import importlib
import inspect
import re

import pytest

MODULES = [
    "tiltrack.geometry",
    "tiltrack.model.projection",
    "tiltrack.model.image_model",
    "tiltrack.model.kinematics",
    "tiltrack.model.steady_state",
    "tiltrack.control.tsai_song",
    "tiltrack.sim.engine",
    "tiltrack.sim.batch",
    "tiltrack.experiments.metrics",
    "tiltrack.sensing",
    "tiltrack.estimation.kalman",
    "tiltrack.estimation.turn_rate",
    "tiltrack.actuation",
    "tiltrack.control.pid",
    "tiltrack.control.integral",
    "tiltrack.control.supervisor",
    "tiltrack.sim.loop",
    "tiltrack.experiments.theorem2",
    "tiltrack.experiments.robustness",
    "tiltrack.scenario",
    "tiltrack.control.step",
    "tiltrack.ros.settings",
]
try:  # the vision extra; installed by `make test`
    import cv2  # noqa: F401

    MODULES += ["tiltrack.vision.render", "tiltrack.vision.detect", "tiltrack.vision.camera",
                "tiltrack.vision.video", "tiltrack.vision.live"]
except ImportError:
    pass
try:  # the ros extra; installed by `make test`
    import rclpy  # noqa: F401

    MODULES += ["tiltrack.ros.convert", "tiltrack.ros.controller_node", "tiltrack.ros.sim_node",
                "tiltrack.ros.main"]
except ImportError:
    pass


def documented_parameters(doc: str) -> set[str]:
    match = re.search(r"Parameters\n\s*-+\n(.*?)(?:\n\s*\n\s*[A-Z][a-z]+\n\s*-+\n|\Z)", doc, re.S)
    if not match:
        return set()
    names: set[str] = set()
    for line in match.group(1).splitlines():
        head = re.match(r"^\s{0,8}(\*{0,2}[\w, *]+?)\s*:", line)
        if head and not line.startswith(" " * 9):
            names.update(n.strip().lstrip("*") for n in head.group(1).split(","))
    return names


def public_functions() -> list[tuple[str, object]]:
    found = []
    for name in MODULES:
        module = importlib.import_module(name)
        for attr in getattr(module, "__all__", []):
            obj = getattr(module, attr)
            if inspect.isfunction(obj):
                found.append((f"{name}.{attr}", obj))
    return found


@pytest.mark.parametrize(("name", "function"), public_functions())
def test_every_argument_is_documented(name: str, function: object) -> None:
    doc = inspect.getdoc(function) or ""
    args = [p for p in inspect.signature(function).parameters]  # type: ignore[arg-type]
    assert doc, f"{name} has no docstring"
    if args:
        missing = set(args) - documented_parameters(doc)
        assert not missing, f"{name}: undocumented {sorted(missing)}"
