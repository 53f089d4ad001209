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
