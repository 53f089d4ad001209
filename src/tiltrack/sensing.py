"""Sensing faults: pixel noise, dropped frames in bursts, outliers and occlusions, all seeded.

Everything random is drawn up front from one `numpy.random.Generator` per trial, so a run is a
pure function of its scenario and seed. Latency is applied by the loop (it delays delivery).
"""

import sys
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tiltrack._jit import compiled_kernel
from tiltrack.model.projection import box_from_features, features_from_box
from tiltrack.params import Sensing

__all__ = ["SensingDraws", "draw_sensing", "drop_chain", "occluded", "round_to_whole_pixels",
           "whole_pixel_box"]


@dataclass(frozen=True)
class SensingDraws:
    """The random part of one trial's sensing, one row per control step.

    Attributes
    ----------
    dropped : ndarray of bool, shape (n,)
        No detection in this frame.
    noise : ndarray, shape (n, 3)
        Noise added to (x_i, y_i, d_x) [px].
    outlier : ndarray of bool, shape (n,)
        The detection is a wrong box.
    outlier_offset : ndarray, shape (n, 3)
        The wrong box: centre offset (x, y) [px] and width factor.
    """

    dropped: NDArray[np.bool_]
    noise: NDArray[np.float64]
    outlier: NDArray[np.bool_]
    outlier_offset: NDArray[np.float64]


def drop_chain(drop_probability: float, mean_burst: float) -> tuple[float, float]:
    """Transition probabilities of the two-state drop chain (Gilbert model).

    A burst of drops starts with probability p_start after a received frame and goes on with
    probability p_stay, so bursts last 1 / (1 - p_stay) frames on average and the long-run
    fraction of drops is p_start / (p_start + 1 - p_stay).

    Parameters
    ----------
    drop_probability : float
        Long-run fraction of dropped frames, in [0, 1).
    mean_burst : float
        Mean burst length [frames], >= 1.

    Returns
    -------
    p_start, p_stay : float
    """
    p_stay = 1.0 - 1.0 / mean_burst
    leave = 1.0 - p_stay
    p_start = drop_probability * leave / (1.0 - drop_probability)
    return min(p_start, 1.0), p_stay


def draw_sensing(sensing: Sensing, n_steps: int, rng: np.random.Generator) -> SensingDraws:
    """Draw one trial's sensing faults.

    Parameters
    ----------
    sensing : Sensing
        The fault settings.
    n_steps : int
        Control steps.
    rng : numpy.random.Generator
        The trial's generator.

    Returns
    -------
    SensingDraws
    """
    p_start, p_stay = drop_chain(sensing.drop_probability, sensing.drop_burst)
    dropped = _drop_states(rng.random(n_steps), p_start, p_stay)
    edges = rng.standard_normal((n_steps, 4)) * sensing.noise_px
    if sensing.noise_model == "corners":
        # Left, right, top, bottom edges: the centre is their mean, the width their difference.
        noise = np.stack([0.5 * (edges[:, 0] + edges[:, 1]), 0.5 * (edges[:, 2] + edges[:, 3]),
                          edges[:, 1] - edges[:, 0]], axis=1)
    else:
        noise = edges[:, :3]
    outlier = rng.random(n_steps) < sensing.outlier_probability
    angle = rng.uniform(0.0, 2.0 * np.pi, n_steps)
    factor = rng.uniform(0.5, 1.5, n_steps)
    offset = np.stack([sensing.outlier_px * np.cos(angle), sensing.outlier_px * np.sin(angle),
                       factor], axis=1)
    return SensingDraws(dropped, noise, outlier, offset)


@compiled_kernel(sys.modules[__name__])
def _drop_states(u: NDArray[np.float64], p_start: float, p_stay: float) -> NDArray[np.bool_]:
    """The drop chain's states from uniform draws: a Markov chain, each frame after the last."""
    dropped = np.zeros(u.shape[0], np.bool_)
    state = False
    for k in range(u.shape[0]):
        state = u[k] < (p_stay if state else p_start)
        dropped[k] = state
    return dropped


def occluded(sensing: Sensing, times: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Whether the target is hidden at each time (the scenario's occlusion intervals).

    Parameters
    ----------
    sensing : Sensing
        Holds the intervals [start, end] [s].
    times : ndarray
        Times [s].

    Returns
    -------
    ndarray of bool
    """
    hidden = np.zeros(np.shape(times), bool)
    for start, end in sensing.occlusions:
        hidden |= (times >= start) & (times <= end)
    return hidden


def whole_pixel_box(features: NDArray[np.float64], cx: ArrayLike, cy: ArrayLike, fx: ArrayLike,
                    fy: ArrayLike, image_width: ArrayLike, image_height: ArrayLike
                    ) -> NDArray[np.float64]:
    """The target's box (left, top, width, height) with its edges on whole pixels.

    What a detector that reports integer boxes (a `sensor_msgs/RegionOfInterest`) delivers:
    each edge of `box_from_features` rounded to the nearest pixel and clipped to the image; a
    box is at least one pixel wide and high.

    Parameters
    ----------
    features : ndarray, shape (..., 3)
        (x_i, y_i, d_x) [px].
    cx, cy, fx, fy : array_like
        Principal point and focal lengths [px].
    image_width, image_height : array_like
        Image size [px].

    Returns
    -------
    ndarray, shape (..., 4)
        Whole numbers [px].
    """
    box = box_from_features(features, cx, cy, fx, fy)
    w, h = np.asarray(image_width, float), np.asarray(image_height, float)
    left = np.clip(np.rint(box[..., 0]), 0.0, w - 1.0)
    top = np.clip(np.rint(box[..., 1]), 0.0, h - 1.0)
    right = np.clip(np.rint(box[..., 0] + box[..., 2]), left + 1.0, w)
    bottom = np.clip(np.rint(box[..., 1] + box[..., 3]), top + 1.0, h)
    return np.stack([left, top, right - left, bottom - top], axis=-1)


def round_to_whole_pixels(features: NDArray[np.float64], cx: ArrayLike, cy: ArrayLike,
                          fx: ArrayLike, fy: ArrayLike, image_width: ArrayLike,
                          image_height: ArrayLike) -> NDArray[np.float64]:
    """The features of `whole_pixel_box`: the centre moves by up to half a pixel, d_x by one.

    Parameters
    ----------
    features : ndarray, shape (..., 3)
        (x_i, y_i, d_x) [px].
    cx, cy, fx, fy : array_like
        Principal point and focal lengths [px].
    image_width, image_height : array_like
        Image size [px].

    Returns
    -------
    ndarray, shape (..., 3)
    """
    return features_from_box(whole_pixel_box(features, cx, cy, fx, fy, image_width,
                                             image_height), cx, cy)
