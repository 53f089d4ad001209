"""Imports run one way: every import in src/tiltrack, lazy ones inside functions included, goes
to its own layer or a layer above it in the design page's table (docs/design.md)."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "src" / "tiltrack"


def layer_table() -> dict[str, int]:
    """The design page's layers: a top-level module or folder of tiltrack -> its layer."""
    text = (ROOT / "docs" / "design.md").read_text()
    section = text.split("## What each folder may import", 1)[1].split("\n## ", 1)[0]
    layers: dict[str, int] = {}
    for number, names in re.findall(r"^\| (\d+) \| (.+) \|$", section, re.MULTILINE):
        for name in re.findall(r"`(\w+)`", names):
            assert name not in layers, f"{name} is in two layers"
            layers[name] = int(number)
    return layers


def unit_of(module: str) -> str:
    """The top-level module or folder of a dotted tiltrack module name."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def imports(path: Path, package_root: Path = PACKAGE) -> list[tuple[int, str]]:
    """(line, imported tiltrack module) for every import statement in a file."""
    relative = path.relative_to(package_root.parent).with_suffix("")
    package = list(relative.parts if path.name == "__init__.py" else relative.parts[:-1])
    if path.name == "__init__.py":
        package = package[:-1]
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                name = ".".join([*base, node.module] if node.module else base)
            else:
                name = node.module or ""
            found.append((node.lineno, name))
    return sorted((line, name) for line, name in found if name.split(".")[0] == "tiltrack")


def test_every_module_has_a_layer() -> None:
    layers = layer_table()
    units = {p.stem if p.is_file() else p.name for p in PACKAGE.iterdir()
             if (p.suffix == ".py" and p.stem != "__init__")
             or (p.is_dir() and (p / "__init__.py").exists())}
    assert units - layers.keys() == set(), "give these a layer in docs/design.md"
    assert layers.keys() - units == set(), "docs/design.md names modules that are gone"


def upward_imports(package_root: Path, layers: dict[str, int]) -> list[str]:
    """Each import in the package that goes to a lower layer (a higher number)."""
    layers = layers | {"__init__": -1}  # the package's own __init__: the version
    upward = []
    for path in sorted(package_root.rglob("*.py")):
        here = unit_of(".".join(path.relative_to(package_root.parent).with_suffix("").parts))
        for line, name in imports(path, package_root):
            there = unit_of(name)
            if there != here and layers[there] > layers[here]:
                upward.append(f"{path.relative_to(package_root.parent)}:{line} imports {name} "
                              f"(layer {layers[there]} below {layers[here]})")
    return upward


def test_no_import_runs_back_up() -> None:
    assert upward_imports(PACKAGE, layer_table()) == []


def test_the_check_finds_lazy_and_relative_imports_back_up(tmp_path: Path) -> None:
    package = tmp_path / "tiltrack"
    (package / "sim").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "sim" / "__init__.py").write_text("from . import loop\n")
    (package / "sim" / "loop.py").write_text(
        "from tiltrack.params import Scenario\n"
        "from ..control import controller\n"
        "def f():\n    from tiltrack.cli import main\n"
        "from ..vision.camera import rendered_camera\n")
    assert upward_imports(package, layer_table()) == [
        "tiltrack/sim/loop.py:4 imports tiltrack.cli (layer 12 below 6)",
        "tiltrack/sim/loop.py:5 imports tiltrack.vision.camera (layer 7 below 6)",
    ]
