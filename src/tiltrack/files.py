"""Reading files from outside: one reader per kind of text file, each failing in one line.

A file that cannot be read, is not text, or does not parse gives a `ParameterError` that names
what it was read as and the file, and says what is wrong; nothing is written before it. The
kinds that need OpenCV (calibration files, videos, images) have their readers in
`tiltrack.vision.live` (`read_calibration`, `open_source`); a CameraInfo's intrinsics are read
by `tiltrack.ros.convert.intrinsics_from_camera_info`.
"""

import tomllib
from pathlib import Path
from typing import Any

from tiltrack.params import ParameterError

__all__ = ["read_toml", "shipped_names", "spec_file"]


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """A TOML file's table (a scenario, a sweep spec).

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What it is read as, for the error: 'scenario file', 'sweep'.

    Returns
    -------
    dict

    Raises
    ------
    ParameterError
        One line: unreadable (missing, a folder, no permission), not UTF-8 text, or not TOML.
    """
    where = f"{what}: {str(path)!r}"
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except OSError as exc:
        raise ParameterError(f"{what}: cannot read {str(path)!r} ({exc.strerror})") from None
    except UnicodeDecodeError as exc:  # (a ValueError too: first)
        raise ParameterError(f"{where} is not UTF-8 text (byte {exc.start}: "
                             f"{exc.object[exc.start:exc.start + 1]!r})") from None
    except ValueError:  # a NUL in the path
        raise ParameterError(f"{what}: {str(path)!r} is not a file name") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{where} is not valid TOML ({str(exc).splitlines()[0]})") from None


def shipped_names(folder: Path) -> list[str]:
    """The names of the TOML specs a package folder ships (`sweeps/`, `tunings/`).

    Parameters
    ----------
    folder : Path

    Returns
    -------
    list of str
        Sorted, without the suffix.
    """
    return sorted(p.stem for p in folder.glob("*.toml"))


def spec_file(spec: str, folder: Path, what: str) -> Path:
    """A spec as the command line gives it: a file (a path, or a name ending in .toml), else
    the name of one that `folder` ships.

    Parameters
    ----------
    spec : str
        A path or a shipped name.
    folder : Path
        The shipped specs' folder.
    what : str
        The command, for the error ('sweep', 'tune').

    Returns
    -------
    Path

    Raises
    ------
    ParameterError
        One line: neither a file nor a shipped name (the shipped ones listed).
    """
    path = Path(spec)
    if path.is_file() or path.suffix == ".toml" or "/" in spec:
        return path
    if spec not in shipped_names(folder):
        raise ParameterError(f"{what}: {spec!r} is neither a file nor one of "
                             f"{', '.join(shipped_names(folder))}")
    return folder / f"{spec}.toml"
