"""The optional extras (vision, ros, ...): how to install one, said the same way everywhere,
and the parts that need one, named in registries as ``"module:name"`` and imported when used."""

import importlib
import json
from collections.abc import Callable
from importlib import metadata
from typing import Any

__all__ = ["entry_point", "install_hint"]


def entry_point(where: str) -> Callable[..., Any]:
    """What a registry names (`tiltrack.sim.world.ENGINES`, `tiltrack.detectors.DETECTORS`),
    imported now: a registry low in the layers names a part above it without importing it.

    Parameters
    ----------
    where : str
        ``"module:name"``.

    Returns
    -------
    callable

    Raises
    ------
    ImportError
        Where the module, or an extra it needs, is not installed.
    """
    module, name = where.split(":")
    found: Callable[..., Any] = getattr(importlib.import_module(module), name)
    return found


def install_hint(extra: str) -> str:
    """How to install an extra, the way this copy of tiltrack was installed.

    Parameters
    ----------
    extra : str
        'vision' or 'ros'.

    Returns
    -------
    str
        "pip install -e '.[vision]'" for an editable install (a clone), else
        "pip install 'tiltrack[vision]'".
    """
    try:
        direct = metadata.distribution("tiltrack").read_text("direct_url.json")
        editable = bool(direct and json.loads(direct).get("dir_info", {}).get("editable"))
    except (metadata.PackageNotFoundError, ValueError):
        editable = False
    return f"pip install -e '.[{extra}]'" if editable else f"pip install 'tiltrack[{extra}]'"
