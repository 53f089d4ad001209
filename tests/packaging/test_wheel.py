"""The package as a user installs it: `python -m build` makes an sdist and, from the sdist, a
wheel that carry the scenarios, the sweep specs, the console's page and py.typed; the wheel,
installed (not editable) in a new venv, runs the paper's experiment and the face through pixels
as the source tree does.

The face's run is `tiltrack run face --vision face` as it ships, so its checks are the face
walk's: the eyes keep the face centred, x_i within 5 px RMS over the last fifth (measured
3.96 px; 9.6 px with the face box alone, its 4 px of assumed noise and Table I's rates), and
the face found in every frame."""

import csv
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import require_extra

require_extra("build")

import tiltrack  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "src" / "tiltrack"
# What the package carries besides its modules: read by the code at run time.
DATA = ["scenarios/*.toml", "sweeps/*.toml", "tunings/*.toml", "console/static/*", "py.typed"]


def data_files() -> set[str]:
    """The package data in the source tree, as paths inside the package (tiltrack/...)."""
    found = {f"tiltrack/{p.relative_to(PACKAGE)}" for pattern in DATA for p in PACKAGE.glob(pattern)}
    assert {"tiltrack/scenarios/paper.toml", "tiltrack/sweeps/theorem2_map.toml",
            "tiltrack/console/static/index.html", "tiltrack/py.typed"} <= found
    return found


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(sdist, wheel): built from a copy of the project (the build writes beside its sources),
    the wheel from the sdist, as `python -m build` does; nothing downloaded."""
    source = tmp_path_factory.mktemp("source")
    for name in ("pyproject.toml", "README.md", "LICENSE", "CHANGELOG.md"):
        shutil.copy2(ROOT / name, source / name)
    shutil.copytree(ROOT / "src", source / "src",
                    ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    dist = tmp_path_factory.mktemp("dist")
    subprocess.run([sys.executable, "-m", "build", "--no-isolation", "--outdir", str(dist),
                    str(source)], check=True, capture_output=True, timeout=600)
    (sdist,), (wheel,) = dist.glob("*.tar.gz"), dist.glob("*.whl")
    return sdist, wheel


def test_the_sdist_and_the_wheel_carry_the_package_data(built: tuple[Path, Path]) -> None:
    sdist, wheel = built
    version = tiltrack.__version__
    assert (sdist.name, wheel.name) == (f"tiltrack-{version}.tar.gz",
                                        f"tiltrack-{version}-py3-none-any.whl")
    modules = {f"tiltrack/{p.relative_to(PACKAGE)}" for p in PACKAGE.rglob("*.py")}
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
        metadata = archive.read(f"tiltrack-{version}.dist-info/METADATA").decode()
        entry_points = archive.read(f"tiltrack-{version}.dist-info/entry_points.txt").decode()
    assert data_files() | modules <= names
    assert not [n for n in names if "__pycache__" in n or n.endswith((".nbi", ".nbc"))]
    assert f"Version: {version}" in metadata.splitlines()
    assert "tiltrack = tiltrack.cli:main" in entry_points
    with tarfile.open(sdist) as archive:
        inside = {n.split("/", 1)[1] for n in archive.getnames() if "/" in n}
    assert {f"src/{n}" for n in data_files() | modules} <= inside
    assert {"pyproject.toml", "README.md", "LICENSE"} <= inside


def _venv_with_the_wheel(where: Path, wheel: Path) -> Path:
    """A new venv holding the wheel, not editable; its dependencies are this environment's,
    seen through a path file (pip installs nothing but the wheel: --no-deps, --no-index)."""
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip",
                    str(where)], check=True, timeout=120)
    python = where / "bin" / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()"
                           "['purelib'])"], check=True, capture_output=True, text=True).stdout
    # Only the directories: a path file's own path files (this environment's editable
    # tiltrack among them) are not read, so tiltrack comes from the wheel alone.
    paths = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    Path(site.strip(), "dependencies.pth").write_text("\n".join(sorted(paths)) + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install",
                    "--no-deps", "--no-index", "--quiet", str(wheel)], check=True, timeout=300)
    return where


def _installed_env() -> dict[str, str]:
    """The environment for the installed command: none of this tree's paths, and this tree's
    kernel cache (keyed on the math's content: the installed copy, the same math, loads the
    kernels the tests compiled instead of compiling them again, tests/unit/test_kernel_cache)."""
    env = {k: v for k, v in os.environ.items() if k not in {"PYTHONPATH", "VIRTUAL_ENV"}}
    cache = os.environ.get("TILTRACK_KERNEL_CACHE") or str(PACKAGE / "__pycache__")
    return env | {"MPLBACKEND": "Agg", "TILTRACK_KERNEL_CACHE": cache}


def _trace(path: Path, *columns: str) -> list[np.ndarray]:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return [np.array([float(row[c]) for row in rows]) for c in columns]


@pytest.mark.long
def test_the_wheel_in_a_new_venv_runs_the_paper_and_the_face(
        built: tuple[Path, Path], tmp_path: Path) -> None:
    require_extra("cv2")  # the face through pixels needs the vision extra
    venv = _venv_with_the_wheel(tmp_path / "venv", built[1])
    env = _installed_env()
    command = venv / "bin" / "tiltrack"

    def run(*args: str) -> str:
        done = subprocess.run([str(command), *args], cwd=tmp_path, env=env, capture_output=True,
                              text=True, timeout=900)
        assert done.returncode == 0, done.stderr[-2000:]
        return done.stdout

    where = subprocess.run([str(venv / "bin" / "python"), "-c",
                            "import tiltrack; print(tiltrack.__file__)"], env=env, check=True,
                           capture_output=True, text=True).stdout.strip()
    assert Path(where).is_relative_to(venv) and not Path(where).is_relative_to(ROOT)
    assert run("--version").strip() == f"tiltrack {tiltrack.__version__}"

    run("paper", "--out", "paper")
    from tiltrack.io import trace_csv
    from tiltrack.scenario import load_builtin
    from tiltrack.sim import simulate

    # The installed package's run is the source tree's, to the last digit of trace.csv.
    assert (tmp_path / "paper" / "trace.csv").read_text() == trace_csv(
        simulate(load_builtin("paper")))
    assert (tmp_path / "paper" / "fig5.png").stat().st_size > 10_000

    run("run", "face", "--vision", "face", "--out", "face")
    metrics = json.loads((tmp_path / "face" / "summary.json").read_text())["metrics"]
    t, x_i = _trace(tmp_path / "face" / "trace.csv", "t", "x_i")
    assert len(t) == load_builtin("face").simulation.n_steps
    last = t >= 0.8 * t[-1]
    assert np.sqrt(np.mean(x_i[last] ** 2)) <= 5.0
    assert metrics["detection_rate"] == 1.0
