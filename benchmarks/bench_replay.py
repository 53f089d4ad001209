"""The rate of a recording's replay through the blob detector, against `live` on a video file
of the same frames, in one run.

    python benchmarks/bench_replay.py [--json FILE] [--seconds S] [--rounds N]

One rendered run of `noisy` (the paper's circle) at 640 x 480, the camera scaled from 320 x
240, is written as `run --video --raw`'s lossless video (FFV1), as an MPEG-4 video of the same
run, as `run --mcap`'s recording (the frames as JPEG, the odometry and the tilt beside them),
and as a Motion-JPEG video of the recording's own frames (JPEG again, at the same quality).
Then, alternating in each round, `live`'s loop reads each video
(`tiltrack.vision.live.run_live`) and the replay reads the recording
(`tiltrack.recording.replay.replay`, as `live --source RECORDING --detector blob`), each
through the same blob detector and controller. Reports frames a second for each (the best
round) and the replay's rate against each. Needs the vision and recording extras.
"""

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from tiltrack.recording.replay import replay
from tiltrack.scenario import load_builtin, scenario_to_toml
from tiltrack.vision.live import run_live


def _tiltrack(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "tiltrack.cli", *args], check=True,
                   capture_output=True, text=True)


def _mjpeg_of(recording: Path, video: Path, rate: float) -> None:
    """A Motion-JPEG video of the recording's own frames, each encoded again at the recording's
    JPEG quality: the same frames as the replay reads, in a video file."""
    import cv2
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from tiltrack.recording.run import JPEG_QUALITY

    writer = None
    with recording.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, _, _, image in reader.iter_decoded_messages(
                topics=["/camera/image_raw/compressed"], log_time_order=True):
            frame = np.asarray(cv2.imdecode(np.frombuffer(bytes(image.data), np.uint8),
                                            cv2.IMREAD_COLOR))
            if writer is None:
                # OpenCV's own MJPEG writer: it takes the quality (FFmpeg's ignores it).
                writer = cv2.VideoWriter(str(video), cv2.CAP_OPENCV_MJPEG,
                                         cv2.VideoWriter.fourcc(*"MJPG"), rate,
                                         (frame.shape[1], frame.shape[0]))
                writer.set(cv2.VIDEOWRITER_PROP_QUALITY, JPEG_QUALITY)
            writer.write(frame)
    assert writer is not None
    writer.release()


def _timed(run: Callable[[], int]) -> float:
    """Wall seconds of one call, which returns the frames it stepped."""
    start = time.perf_counter()
    run()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path, help="also write the figures as JSON")
    parser.add_argument("--seconds", type=float, default=10.0, help="robot time [s]")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds")
    args = parser.parse_args()
    base = load_builtin("noisy")  # the circle (a moving target and robot: every frame changes)
    cam = base.camera
    scenario = dataclasses.replace(
        base, camera=dataclasses.replace(cam, fx=2 * cam.fx, fy=2 * cam.fy, cx=2 * cam.cx,
                                         cy=2 * cam.cy, image_width=640, image_height=480),
        vision=dataclasses.replace(base.vision, detector="blob"),
        simulation=dataclasses.replace(base.simulation, duration=args.seconds))
    frames = scenario.simulation.n_steps
    with tempfile.TemporaryDirectory() as folder:
        here = Path(folder)
        (here / "static640.toml").write_text(scenario_to_toml(scenario))
        toml = str(here / "static640.toml")
        _tiltrack("run", toml, "--out", str(here / "run"), "--video", str(here / "view.avi"),
                  "--raw", "--mcap", str(here / "run.mcap"))
        _tiltrack("run", toml, "--out", str(here / "run"), "--video", str(here / "view.mp4"),
                  "--raw")  # the same frames (a seeded run), lossy as the recording's JPEG
        recording = here / "run.mcap"
        _mjpeg_of(recording, here / "jpeg.avi", scenario.simulation.control_rate)
        videos = {"ffv1": str(here / "view.avi"), "mp4v": str(here / "view.mp4"),
                  "mjpg": str(here / "jpeg.avi")}

        def live(video: str) -> Callable[[], int]:
            return lambda: run_live(video, "blob", scenario).frames

        def replayed() -> int:
            return len(replay(recording, scenario, "image", detector="blob").commands)

        runs = {f"live_{codec}_s": live(video) for codec, video in videos.items()}
        runs["replay_mcap_s"] = replayed
        assert all(run() == frames for run in runs.values())  # (and the kernels loaded)
        times: dict[str, list[float]] = {name: [] for name in runs}
        for _ in range(args.rounds):
            for name, run in runs.items():
                times[name].append(_timed(run))
        sizes = {f"{codec}_bytes": Path(video).stat().st_size for codec, video in videos.items()}
        sizes["mcap_bytes"] = recording.stat().st_size
    best = {name: min(values) for name, values in times.items()}
    fps = {name.replace("_s", "_fps"): frames / seconds for name, seconds in best.items()}
    figures = {"frames": frames, "size": "640x480", **sizes, **best, **fps,
               **{f"replay_over_live_{codec}": best[f"live_{codec}_s"] / best["replay_mcap_s"]
                  for codec in videos},
               "rounds": times}
    print(f"{frames} frames of 640 x 480 through the blob detector and the controller, best "
          f"of {args.rounds} alternating rounds:")
    for codec in videos:
        print(f"  live on the video file ({codec}, {sizes[codec + '_bytes'] / 1e6:.1f} MB): "
              f"{fps[f'live_{codec}_fps']:.1f} frames/s")
    ratios = ", ".join(f"x{figures[f'replay_over_live_{codec}']:.2f} {codec}'s"
                       for codec in videos)
    print(f"  replay of the recording (JPEG frames, {sizes['mcap_bytes'] / 1e6:.1f} MB): "
          f"{fps['replay_mcap_fps']:.1f} frames/s ({ratios} live rate)")
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
