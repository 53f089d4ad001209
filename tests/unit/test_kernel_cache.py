"""The kernels' cache is keyed on the math's content, not on where it lies: the same module in
another folder (a wheel installed beside the source tree) loads the machine code compiled from
the first, and an edit compiles afresh."""

import os
import subprocess
import sys
from pathlib import Path

MODULE = '''import sys

from tiltrack._jit import compiled_kernel


@compiled_kernel(sys.modules[__name__])
def triple(x: float) -> float:
    return 3.0 * x
'''

PROBE = '''import sys
sys.path.insert(0, sys.argv[1])
from maths import triple
value = triple(2.0)
print("loaded" if sum(triple.stats.cache_hits.values()) else "compiled", value)
'''


def _probe(folder: Path, cache: Path) -> str:
    env = os.environ | {"TILTRACK_KERNEL_CACHE": str(cache)}
    done = subprocess.run([sys.executable, "-c", PROBE, str(folder)], env=env, check=True,
                          capture_output=True, text=True, timeout=300)
    return done.stdout.strip()


def test_the_same_math_elsewhere_loads_its_kernel_and_an_edit_compiles_afresh(
        tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    for place, text in (("tree", MODULE), ("installed", MODULE),
                        ("edited", MODULE.replace("3.0 * x", "3.0 * x  # edited"))):
        (tmp_path / place / "math").mkdir(parents=True)
        (tmp_path / place / "math" / "maths.py").write_text(text)
    assert _probe(tmp_path / "tree" / "math", cache) == "compiled 6.0"
    assert _probe(tmp_path / "tree" / "math", cache) == "loaded 6.0"
    assert _probe(tmp_path / "installed" / "math", cache) == "loaded 6.0"
    assert _probe(tmp_path / "edited" / "math", cache) == "compiled 6.0"  # other content
