"""The optional extras (vision, ros): how to install one, said the same way everywhere."""

import json
from importlib import metadata

__all__ = ["install_hint"]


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
