"""Every public function of the math and simulation API documents each of its arguments
(numpydoc 'Parameters'), as python-control does."""

import importlib
import inspect
import math
import re
from pathlib import Path

import pytest

MODULES = [
    "tiltrack.geometry",
    "tiltrack.model.projection",
    "tiltrack.model.image_model",
    "tiltrack.model.kinematics",
    "tiltrack.sim.steady_state",
    "tiltrack.control.tsai_song",
    "tiltrack.sim.engine",
    "tiltrack.sim.batch",
    "tiltrack.experiments.metrics",
    "tiltrack.sensing",
    "tiltrack.actuation",
    "tiltrack.sim.loop",
    "tiltrack.sim.world",
    "tiltrack.experiments.theorem2",
    "tiltrack.experiments.robustness",
    "tiltrack.scenario",
    "tiltrack.control.controller",
    "tiltrack.control.supervision",
    "tiltrack.control.laws",
    "tiltrack.control.actuators",
    "tiltrack.estimation.tracker",
    "tiltrack.control.settings",
    "tiltrack.progress",
    "tiltrack.extras",
    "tiltrack.arguments",
    "tiltrack.detectors",
    "tiltrack.experiments.soak",
    "tiltrack.console.protocol",
    "tiltrack.console.access",
    "tiltrack.console.operator",
    "tiltrack.console.talk",
]
try:  # the vision extra; installed by `make test`
    import cv2  # noqa: F401

    MODULES += ["tiltrack.vision.render", "tiltrack.vision.detect", "tiltrack.vision.camera",
                "tiltrack.vision.video", "tiltrack.vision.live", "tiltrack.console.frames",
                "tiltrack.console.process"]
except ImportError:
    pass
try:  # the physics extra; installed by `make test`
    import mujoco  # noqa: F401

    MODULES += ["tiltrack.physics.mjcf", "tiltrack.physics.world"]
except ImportError:
    pass
try:  # the console extra; installed by `make test`
    import starlette  # noqa: F401

    MODULES += ["tiltrack.console.server"]
except ImportError:
    pass
try:  # the ros extra; installed by `make test`
    import rclpy  # noqa: F401

    MODULES += ["tiltrack.ros.convert", "tiltrack.ros.controller_node", "tiltrack.ros.sim_node",
                "tiltrack.ros.main", "tiltrack.ros.console_node"]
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


def readme_synopsis() -> dict[str, set[str]]:
    """The flags the guide's "Commands" block gives each command ('run', 'ros sim', ...)."""
    text = (DOCS / "getting-started.md").read_text()
    block = text.split("## Commands", 1)[1].split("```sh\n", 1)[1].split("```", 1)[0]
    flags: dict[str, set[str]] = {}
    command = ""
    for line in block.splitlines():
        words = line.split("#", 1)[0].split()
        if words and words[0] == "tiltrack":
            command = _command_name(words)
            flags.setdefault(command, set())
        flags[command] |= set(re.findall(r"--[a-z][a-z0-9-]*", line.split("#", 1)[0]))
    return flags


def _command_name(words: list[str]) -> str:
    """'run', 'ros sim', ...: the command of a `tiltrack ...` line split into words."""
    return " ".join(words[1:3] if len(words) > 2 and words[1] in ("ros", "vision", "world")
                    else words[1:2])


def help_flags() -> dict[str, set[str]]:
    """Each command's options, as its --help lists them."""
    import argparse

    from tiltrack.cli import _parser

    def commands(parser: argparse.ArgumentParser, prefix: str) -> dict[str, set[str]]:
        found: dict[str, set[str]] = {}
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, child in action.choices.items():
                    found |= commands(child, f"{prefix} {name}".strip())
        if prefix and not found:
            found[prefix] = {o for a in parser._actions for o in a.option_strings
                             if o.startswith("--") and o != "--help"}
        return found

    return commands(_parser(), "")


def test_the_guide_s_synopsis_is_the_help() -> None:
    readme, helped = readme_synopsis(), help_flags()
    assert set(readme) == set(helped)
    for command, flags in helped.items():
        # --ros-args is rclpy's (everything after it goes to the node), not an option of ours.
        assert readme[command] - {"--ros-args"} == flags, command


def documented_commands() -> list[tuple[str, str]]:
    """Every `tiltrack ...` command the README and the site's pages give, in code blocks and
    inline code: (page, command line)."""
    found = []
    for page in [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]:
        text = page.read_text()
        blocks = re.findall(r"```(?:sh|bash|console)?\n(.*?)```", text, re.S)
        lines = [line for block in blocks for line in block.splitlines()]
        lines += re.findall(r"`(tiltrack [^`]+)`", re.sub(r"```.*?```", "", text, flags=re.S))
        for line in lines:
            line = re.sub(r"^\S*/bin/", "", line.split("#", 1)[0].strip().removeprefix("$ "))
            if line.startswith("tiltrack "):
                found.append((str(page.relative_to(ROOT)), line))
    return found


def test_every_documented_command_runs_as_its_help_says() -> None:
    # Each page's commands, not only the synopsis: a command that exists and flags it takes.
    from tiltrack.cli import _parser

    top = {o for a in _parser()._actions for o in a.option_strings if o.startswith("--")}
    helped = help_flags() | {"scenarios": set(), "show": set(), "": top}
    wrong = []
    for page, line in documented_commands():
        words = line.split("--ros-args", 1)[0].split()
        command = "" if words[1].startswith("--") else _command_name(words)
        if command not in helped and words[1] in ("ros", "vision", "world"):
            continue  # the group itself ("the `tiltrack ros` nodes")
        flags = set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", " ".join(words)))
        if command not in helped or not flags <= helped[command]:
            wrong.append(f"{page}: {line}")
    assert not wrong, wrong
    assert len(documented_commands()) > 80


def test_the_readme_is_a_front_door_whose_links_resolve() -> None:
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) < 250
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    assert targets
    missing = [t for t in targets if "://" not in t and not (ROOT / t).exists()]
    assert not missing, missing


_ISSUE_NUMBER = re.compile(r"\bissues? ?#?\d+", re.IGNORECASE)


def test_no_issue_number_in_the_code_or_the_docs() -> None:
    # A reader knows nothing of the tracker's numbers: the words say what changed, and the
    # changelog keeps the history.
    files = [ROOT / "README.md", *DOCS.rglob("*.md"), *(ROOT / "src" / "tiltrack").rglob("*")]
    named = [f"{path.relative_to(ROOT)}: {match.group()}" for path in files
             if path.is_file() and path.suffix in {".md", ".py", ".toml", ".js", ".html", ".css"}
             for match in _ISSUE_NUMBER.finditer(path.read_text())]
    assert named == []
    assert _ISSUE_NUMBER.search("as issue 13 asked") and _ISSUE_NUMBER.search("Issues #4")


def test_every_public_module_is_in_the_api_reference() -> None:
    listed = set(re.findall(r"(?m)^::: (tiltrack[\w.]*)$", "".join(
        page.read_text() for page in (DOCS / "reference").glob("*.md"))))
    modules = {".".join(path.relative_to(ROOT / "src").with_suffix("").parts)
               for path in (ROOT / "src" / "tiltrack").rglob("*.py")
               if not path.name.startswith("_") and path.name != "cli.py"}
    assert modules - listed == set()
    assert listed - modules == set()


_INTERVAL = re.compile(r"([\[(])\s*([^,\[\]()]+?),\s*([^,\[\]()]+?)\s*([\])])")


def _endpoint(text: str) -> float | None:
    """A documented or message endpoint as a number: 1e6, -2 pi, -pi/2, 2^63 - 1; None if it is
    not one (a name such as `gate`)."""
    expr = text.replace("^", "**").replace(",", "")
    expr = re.sub(r"(\d)\s*pi", r"\1*pi", expr)
    if not re.fullmatch(r"[-+0-9.e*/ ]+", expr.replace("pi", "")):
        return None
    return float(eval(expr, {"__builtins__": {}}, {"pi": math.pi}))  # digits and pi only


def _intervals(text: str) -> list[tuple[str, float | None, float | None, str]]:
    return [(m[0], _endpoint(m[1]), _endpoint(m[2]), m[3]) for m in _INTERVAL.findall(text)]


def _readme_row(section: str, key: str) -> str:
    text = (DOCS / "scenarios.md").read_text()
    start = text.index(f"\n`[{section}]`")
    table = text[start:text.index("\n\n", text.index("| --- |", start))]
    rows = [row for row in table.splitlines()
            if row.startswith("| ") and f"`{key}`" in row.split("|")[1]]
    assert len(rows) == 1, (section, key)
    return rows[0]


ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"


# Ranges that hang on another setting: the scenario page says so in words.
DEPENDENT_RANGES = {"camera.cx": "inside the image", "camera.cy": "inside the image",
                    "controller.desired": "inside the image",
                    "estimator.gross_gate": "[`gate`, 1e6]"}


def test_the_scenario_page_gives_every_numeric_settings_range() -> None:
    # The range each one-line error states is in the scenario page's key table.
    from tests.unit.test_bad_inputs import _numeric_settings
    from tiltrack.params import ParameterError, Scenario
    from tiltrack.scenario import scenario_from_dict

    missing = []
    for section, key, element, value in _numeric_settings():
        given: object = value
        if element is not None:
            given = list(getattr(getattr(Scenario(), section), key))
            given[element] = value  # type: ignore[index]
        with pytest.raises(ParameterError) as info:
            scenario_from_dict({section: {key: given}})
        stated = _intervals(str(info.value).split(" (got ")[0])
        if not stated:
            continue  # a product's cap (duration x rate) or a sign, stated in words
        row = _readme_row(section, key)
        name = f"{section}.{key}"
        if name in DEPENDENT_RANGES:
            if DEPENDENT_RANGES[name] not in row:
                missing.append(name)
            continue
        def same(x: float | None, y: float | None) -> bool:
            return x is not None and y is not None and math.isclose(x, y, rel_tol=1e-5)

        if not any(same(lo, a) and same(hi, b) and (o1, c1) == (o2, c2)
                   for o1, lo, hi, c1 in stated for o2, a, b, c2 in _intervals(row)):
            missing.append(f"{name}: {stated[0]}")
    assert not missing, missing
