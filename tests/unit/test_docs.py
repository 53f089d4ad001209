"""Every public function of the math and simulation API documents each of its arguments
(numpydoc 'Parameters'), as python-control does."""

import importlib
import importlib.util
import inspect
import re
from pathlib import Path
from typing import Any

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
    "tiltrack.controllers",
    "tiltrack.experiments.soak",
    "tiltrack.experiments.tuning",
    "tiltrack.experiments.learning",
    "tiltrack.experiments.cluster",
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
try:  # the recording extra; installed by `make test`
    import mcap  # noqa: F401
    import rosbags  # noqa: F401

    MODULES += ["tiltrack.recording.messages", "tiltrack.recording.mcap_file",
                "tiltrack.recording.run", "tiltrack.recording.replay",
                "tiltrack.recording.images"]
except ImportError:
    pass
try:  # the gym extra; installed by `make test`
    import gymnasium  # noqa: F401

    MODULES += ["tiltrack.gym.env", "tiltrack.gym.policy"]
except ImportError:
    pass
try:  # the ros extra; installed by `make test`
    import rclpy  # noqa: F401

    MODULES += ["tiltrack.ros.convert", "tiltrack.ros.controller_node", "tiltrack.ros.sim_node",
                "tiltrack.ros.record",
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


def _scenario_keys_hook() -> Any:
    """The site's hook that generates the scenario key reference (docs/hooks)."""
    return _hook("scenario_keys")


def _hook(name: str) -> Any:
    """One of the site's hooks (docs/hooks/NAME.py)."""
    spec = importlib.util.spec_from_file_location(name, DOCS / "hooks" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"


def test_every_scenario_key_has_a_rule_and_its_row_in_the_generated_reference() -> None:
    # The reference is read off the rules the checks read: each key's row states its rule's
    # words and its default, so a range changed in params.py changes the page with it.
    import dataclasses

    from tiltrack.params import OneOf, Range, rules_of
    from tiltrack.scenario import SECTIONS

    hook = _scenario_keys_hook()
    page = hook.on_page_markdown(f"before\n{hook.MARKER}\nafter")
    for section, cls in SECTIONS.items():
        rules = rules_of(cls)
        keys = [f.name for f in dataclasses.fields(cls)]
        assert list(rules) == keys, (section, set(keys) - set(rules))
        table = page[page.index(f"### `[{section}]`"):].split("\n\n### ")[0]
        for key, rule in rules.items():
            rows = [row for row in table.splitlines()
                    if row.startswith("| ") and f"`{key}`" in row.split(" | ")[0]]
            assert len(rows) == 1, (section, key)
            wanted = [f"`{c}`" for c in rule.names()] if isinstance(rule, OneOf) else \
                [rule.words().replace("|", "\\|")]
            assert all(w in rows[0] for w in wanted), (section, key, rows[0])
            if isinstance(rule, Range) and not isinstance(getattr(cls(), key), tuple):
                assert hook._default_text(getattr(cls(), key)) in rows[0].split(" | ")[1]
    assert "`desired_distance`" in page and page.startswith("before\n###")


def test_the_reference_fails_the_build_on_a_key_its_docstring_leaves_out() -> None:
    from dataclasses import dataclass

    from tiltrack.params import Range, setting

    @dataclass(frozen=True)
    class Half:
        """A section with one key described.

        Attributes
        ----------
        known : float
            Described.
        """

        known: float = setting(1.0, Range(0.0, 2.0))
        unknown: float = setting(1.0, Range(0.0, 2.0))

    with pytest.raises(ValueError, match=r"\[half\].*not \['unknown'\]"):
        _scenario_keys_hook().section_table("half", Half)


def test_a_value_out_of_its_range_is_refused_in_its_rule_s_words() -> None:
    # Every check of a numeric key goes through its rule: the message is the rule's words with
    # the range's ends, as the reference states them.
    from tests.unit.test_bad_inputs import _numeric_settings
    from tiltrack.params import ParameterError, Scenario, rules_of
    from tiltrack.scenario import SECTIONS, scenario_from_dict

    checked = 0
    for section, key, element, value in _numeric_settings():
        given: object = value
        if element is not None:
            given = list(getattr(getattr(Scenario(), section), key))
            given[element] = value  # type: ignore[index]
        rule = rules_of(SECTIONS[section])[key]
        part = getattr(Scenario(), section)
        lo, hi = rule.bounds(part)
        if rule.admits(float(value), lo, hi):  # type: ignore[arg-type]
            continue  # allowed by its range, refused by a relation (duration x rate)
        with pytest.raises(ParameterError) as info:
            scenario_from_dict({section: {key: given}})
        name = f"{section}.{key}" + ("" if element is None else f"[{element}]")
        assert str(info.value).startswith(f"{name}: must be {rule.words(lo, hi)} (got "), \
            str(info.value)
        checked += 1
    assert checked > 150


def test_the_robustness_page_shows_the_mode_policy_the_step_reads() -> None:
    from tiltrack.control.modes import EVENTS, MODE_NAMES, TRANSITIONS

    hook = _hook("mode_table")
    assert hook.MARKER in (DOCS / "robustness.md").read_text()
    rows = hook.on_page_markdown(hook.MARKER).splitlines()[2:]
    assert len(rows) == len(TRANSITIONS)
    for row, line in zip(TRANSITIONS, rows, strict=True):
        assert line == (f"| `{MODE_NAMES[row.source]}` | {EVENTS[row.event]} | "
                        f"`{MODE_NAMES[row.target]}` |")
