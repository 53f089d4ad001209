"""Vision speed, single core: the renderer, each detector and the whole loop through pixels.

    python benchmarks/bench_vision.py [--json FILE]

Frames per second at 640 x 480 and 320 x 240: rendering; detecting while tracking (the
search window around the last box) and from scratch (the whole frame); and the whole closed
loop (render, detect, estimator, supervisor, law, plant) on the paper's circle, against the
same loop with exact features measured in the same run. OpenCV is held to one thread.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import dataclasses
import json

import cv2
import numpy as np

import _timing as timing
from tiltrack.params import Camera, Scenario, Vision
from tiltrack.scenario import load_builtin
from tiltrack.sim import simulate
from tiltrack.sim.loop import run_loop
from tiltrack.vision.detect import make_detector
from tiltrack.vision.render import make_scene, render_frame

SIZES = {"640x480": Camera(fx=588.0, fy=624.0, cx=320.0, cy=240.0, image_width=640,
                           image_height=480),
         "320x240": Camera()}
KINDS = {"blob": "ball", "aruco": "marker", "face": "face"}
FRAMES = 300


def _frames(kind: str, cam: Camera, width: float) -> list[np.ndarray]:
    scene = make_scene(kind, cam.image_width, cam.image_height, seed=1)
    out = []
    for k in range(FRAMES):
        target = np.array([0.15 * np.sin(k / 40), 0.2, 1.2 + 0.3 * np.cos(k / 50)])
        out.append(render_frame(scene, cam.fx, cam.fy, cam.cx, cam.cy, cam.dy, 0.0, 0.0, 0.0,
                                0.0, target, np.pi + 0.3 * np.sin(k / 30), width, k / 30, k))
    return out


def time_render(kind: str, cam: Camera, width: float) -> tuple[int, float]:
    return timing.best_of(lambda: len(_frames(kind, cam, width)), 2)


def time_detect(detector: str, frames: list[np.ndarray], cam: Camera, tracking: bool
                ) -> tuple[int, float]:
    def run() -> int:
        det = make_detector(detector, cam)
        for frame in frames:
            if not tracking:
                det.reset()
            det.detect(frame)
        return len(frames)

    return timing.best_of(run, 2)


def _loop_scenario(cam: Camera, detector: str) -> Scenario:
    paper = load_builtin("paper")
    width = 0.16 if detector == "face" else 0.12
    desired = (0.0, 0.0, 80.0) if cam.image_width == 640 else paper.controller.desired
    return dataclasses.replace(
        paper, camera=cam, target=dataclasses.replace(paper.target, width=width),
        controller=dataclasses.replace(paper.controller, desired=desired),
        vision=Vision(detector=detector),
        simulation=dataclasses.replace(paper.simulation, duration=20.0))


def time_loop(cam: Camera, detector: str) -> tuple[int, float]:
    scenario = _loop_scenario(cam, detector)
    return timing.best_of(lambda: len(simulate(scenario)["t"]), 2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", help="also write the results to this file")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    results: dict[str, float] = {}
    for size, cam in SIZES.items():
        exact = dataclasses.replace(_loop_scenario(cam, "blob"), vision=Vision())
        # The full loop (run_loop), not the ideal kernel: the same pipeline, exact features.
        items, seconds = timing.best_of(lambda s=exact: run_loop([s])[0].shape[1], 2)
        base = items / seconds
        results[f"{size}/loop_exact"] = base
        print(f"{size}: the full loop with exact features (the reference): {base:7.0f} steps/s")
        for detector, kind in KINDS.items():
            width = 0.16 if detector == "face" else 0.12
            items, seconds = time_render(kind, cam, width)
            render = items / seconds
            frames = _frames(kind, cam, width)
            tracking = FRAMES / time_detect(detector, frames, cam, True)[1]
            few = frames[:60] if detector == "face" else frames  # the full face search is slow
            scratch = len(few) / time_detect(detector, few, cam, False)[1]
            items, seconds = time_loop(cam, detector)
            loop = items / seconds
            results.update({f"{size}/{kind}/render": render, f"{size}/{detector}/tracking": tracking,
                            f"{size}/{detector}/full_frame": scratch,
                            f"{size}/{detector}/loop": loop})
            print(f"{size}: {kind:6s} render {render:7.0f} fps | {detector:5s} detect "
                  f"{tracking:7.0f} fps tracking, {scratch:6.0f} fps full frame | whole loop "
                  f"{loop:6.0f} fps (x{loop / base:.2f} of the exact-feature loop)")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
