"""Inputs that once ended in a traceback (issue 14's four) give the one-line error and exit 2."""

from pathlib import Path

import pytest

from tests.conftest import require_extra
from tiltrack.cli import main
from tiltrack.params import ParameterError
from tiltrack.scenario import scenario_from_dict


@pytest.mark.parametrize(("table", "reason"), [
    ({"simulation": {"duration": 1e308}},
     "simulation.duration: must be <= 20000000 control periods (duration * control_rate)"),
    ({"camera": {"fx": 1e300}}, "camera.fx: must be in (0, 100000] px (got 1e+300)"),
    ({"camera": {"fy": 1e300}}, "camera.fy: must be in (0, 100000] px (got 1e+300)"),
    ({"target": {"width": 1e300}}, "target.width: must be in (0, 10] m (got 1e+300)"),
    # TOML's integers have no bound: one beyond a float's range is an infinity, out of range.
    ({"camera": {"fx": 10**400}}, "camera.fx: must be in (0, 100000] px (got inf)"),
    ({"robot": {"theta": -10**400}}, "robot.theta: must be in [-2 pi, 2 pi] rad"),
])
def test_overflowing_settings_are_one_line_and_exit_2(tmp_path: Path, table: dict[str, dict],
                                                       reason: str,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    with pytest.raises(ParameterError) as info:
        scenario_from_dict(table)
    assert reason in str(info.value) and "\n" not in str(info.value)
    section, values = next(iter(table.items()))
    key, value = next(iter(values.items()))
    path = tmp_path / "bad.toml"
    path.write_text(f"[{section}]\n{key} = {value!r}\n")
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert reason in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()


def test_a_calibration_file_that_is_not_yaml_is_one_line(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    cv2 = require_extra("cv2")
    from tiltrack.vision.live import read_calibration

    bad = tmp_path / "calib.yaml"
    bad.write_text("camera_matrix: [1, 2\n  : x")
    with pytest.raises(ParameterError) as info:
        read_calibration(bad)
    message = str(info.value)
    assert message.startswith(f"calibration: {str(bad)!r} is not an OpenCV calibration file")
    assert "\n" not in message
    clip = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (320, 240))
    import numpy as np

    for _ in range(3):
        writer.write(np.zeros((240, 320, 3), np.uint8))
    writer.release()
    assert main(["live", "--source", str(clip), "--detector", "blob", "--calibration", str(bad),
                 "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "is not an OpenCV calibration file" in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()


def _numeric_settings() -> list[tuple[str, str, int | None, object]]:
    """(section, key, element or None, a value) of every numeric setting: huge either way."""
    import dataclasses
    import typing

    from tiltrack.params import Scenario

    cases = []
    for section in dataclasses.fields(Scenario):
        cls = section.type if isinstance(section.type, type) else None
        if cls is None or not dataclasses.is_dataclass(cls):
            continue
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            hint = hints[f.name]
            args = typing.get_args(hint)
            base = next((a for a in args if a is not type(None)), hint) \
                if type(None) in args else hint
            if base in (float, int):
                huge = 10**30 if base is int else 1e300
                cases += [(section.name, f.name, None, huge), (section.name, f.name, None, -huge)]
            elif typing.get_origin(base) is tuple and typing.get_args(base)[0] is float:
                n = len(getattr(cls(), f.name)) if typing.get_args(base)[-1] is not Ellipsis \
                    else 0
                cases += [(section.name, f.name, i, v) for i in range(n) for v in (1e300, -1e300)]
    return cases


@pytest.mark.parametrize(("section", "key", "element", "value"), _numeric_settings(),
                         ids=lambda v: str(v))
def test_every_numeric_setting_has_a_range(section: str, key: str, element: int | None,
                                           value: object) -> None:
    # Issue 14: a physical range, not only a sign. A value far beyond any robot's is refused in
    # one line that names the setting and gives its range.
    from tiltrack.params import Scenario

    if element is None:
        given: object = value
    else:
        default = list(getattr(getattr(Scenario(), section), key))
        default[element] = value
        given = default
    with pytest.raises(ParameterError) as info:
        scenario_from_dict({section: {key: given}})
    message = str(info.value)
    name = f"{section}.{key}" + ("" if element is None else f"[{element}]")
    assert message.startswith(name) and "\n" not in message, message
    assert "must be" in message and ("[" in message or "(" in message), message


# Issue 14, item 2: files from outside, each read by one helper, fail in one line that names
# the file, with exit 2 and nothing written.

NOT_TEXT = bytes(range(128, 256)) * 3


def _one_line_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str], *said: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("tiltrack"), err
    for words in said:
        assert words in err, err
    return err


@pytest.mark.parametrize(("content", "said"), [
    (None, "cannot read"),                           # no such file
    (NOT_TEXT, "is not UTF-8 text"),
    (b"\xef\xbb\xbf[camera]\nfx = \n", "is not valid TOML"),
    (b"[camera\nfx = 300\n", "is not valid TOML"),
    (b"", None),                                      # empty: every default, a valid scenario
])
def test_a_malformed_scenario_or_sweep_file_is_one_line(tmp_path: Path, content: bytes | None,
                                                        said: str | None,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    path = tmp_path / "input.toml"
    if content is not None:
        path.write_bytes(content)
    out = tmp_path / "out"
    if said is None:
        from tiltrack.scenario import load_scenario

        assert load_scenario(path).name == "input"
        return
    _one_line_exit_2(["run", str(path), "--out", str(out)], capsys, "scenario file",
                     str(path), said)
    _one_line_exit_2(["sweep", str(path), "--out", str(out), "--in-process"], capsys, "sweep",
                     str(path), said)
    _one_line_exit_2(["show", str(path)], capsys, str(path), said)
    assert not out.exists()


def test_a_folder_given_as_a_scenario_is_one_line(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    _one_line_exit_2(["run", str(tmp_path), "--out", str(tmp_path / "out")], capsys,
                     "scenario file", "cannot read")


def _calibration(tmp_path: Path, matrix: object, **extra: object) -> Path:
    cv2 = require_extra("cv2")
    import numpy as np

    path = tmp_path / "calib.yaml"
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    storage.write("camera_matrix", np.asarray(matrix, dtype=float))
    for key, value in extra.items():
        storage.write(key, np.asarray(value, dtype=float) if isinstance(value, list) else value)
    storage.release()
    return path


GOOD_K = [[300.0, 0.0, 160.0], [0.0, 310.0, 120.0], [0.0, 0.0, 1.0]]


@pytest.mark.parametrize(("matrix", "extra", "said"), [
    (GOOD_K, {"image_width": 320, "image_height": 240}, None),
    ([[300.0, 0.0], [0.0, 310.0]], {}, "needs camera_matrix, a 3 x 3 matrix"),
    ([[float("nan"), 0, 160], [0, 310, 120], [0, 0, 1]], {}, "camera.fx: must be in (0, 100000] px"),
    ([[-300.0, 0, 160], [0, 310, 120], [0, 0, 1]], {}, "camera.fx: must be in (0, 100000] px"),
    ([[300.0, 0, 160], [0, 1e300, 120], [0, 0, 1]], {}, "camera.fy: must be in (0, 100000] px"),
    (GOOD_K, {"image_width": 100}, "camera.cx: must be in [0, 100] px (got 160.0)"),
    (GOOD_K, {"image_height": 0}, "camera.image_height: must be an integer in [1, 100000]"),
    (GOOD_K, {"image_width": 320.5}, "camera.image_width: must be an integer in [1, 100000]"),
    (GOOD_K, {"distortion_coefficients": [0.1, float("inf"), 0, 0, 0]},
     "distortion_coefficients must be 4, 5, 8, 12 or 14 finite numbers"),
    (GOOD_K, {"distortion_coefficients": [0.1, 0.2, 0.3]},
     "distortion_coefficients must be 4, 5, 8, 12 or 14 finite numbers"),
])
def test_a_calibration_file_out_of_range_is_one_line(tmp_path: Path, matrix: object,
                                                     extra: dict, said: str | None) -> None:
    from tiltrack.vision.live import read_calibration

    path = _calibration(tmp_path, matrix, **extra)
    if said is None:
        intrinsics, distortion = read_calibration(path)
        assert intrinsics == {"fx": 300.0, "fy": 310.0, "cx": 160.0, "cy": 120.0,
                              "image_width": 320.0, "image_height": 240.0}
        assert distortion is None
        return
    with pytest.raises(ParameterError) as info:
        read_calibration(path)
    message = str(info.value)
    assert message.startswith(f"calibration: {str(path)!r}") and said in message, message
    assert "\n" not in message


@pytest.mark.parametrize(("text", "suffix"), [
    ("<?xml version='1.0'?><opencv_storage><camera_matrix", ".xml"),
    ("%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   data: [", ".yaml"),
    ("", ".yaml"),
])
def test_a_truncated_calibration_file_is_one_line(tmp_path: Path, text: str, suffix: str) -> None:
    require_extra("cv2")
    from tiltrack.vision.live import read_calibration

    path = tmp_path / f"calib{suffix}"
    path.write_text(text)
    with pytest.raises(ParameterError) as info:
        read_calibration(path)
    assert str(info.value).startswith(f"calibration: {str(path)!r}")
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(("make", "said"), [
    (lambda d: d / "none.avi", "is not a file or a camera index"),
    (lambda d: (d / "text.avi").write_text("not a video\n" * 50) and d / "text.avi",
     "cannot open"),
    (lambda d: (d / "empty.mp4").write_bytes(b"") or d / "empty.mp4", "cannot open"),
    (lambda d: "99999999999999999999", "a camera index must be in [0, 1023]"),
])
def test_a_video_source_that_is_not_one_is_one_line(tmp_path: Path, make: object, said: str,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    require_extra("cv2")
    source = str(make(tmp_path))  # type: ignore[operator]
    out = tmp_path / "out"
    _one_line_exit_2(["live", "--source", source, "--detector", "blob", "--out", str(out)],
                     capsys, "--source", said)
    _one_line_exit_2(["vision", "pick-colour", "--source", source, "--box", "1,1,4,4"], capsys,
                     "--source")
    assert not out.exists()
