"""Sensing faults: pixel noise, dropped frames in bursts, outliers and occlusions, all seeded.

Everything random is drawn up front from one `numpy.random.Generator` per trial, so a run is a
pure function of its scenario and seed. Latency is applied by the loop (it delays delivery).
"""

import sys
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tiltrack._jit import compiled_kernel
from tiltrack.model.projection import box_from_features, features_from_box
from tiltrack.params import Sensing

__all__ = ["SensingDraws", "draw_sensing", "draw_sensing_into", "drop_chain", "occluded",
           "round_to_whole_pixels", "whole_pixel_box"]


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
    draws = SensingDraws(np.zeros(n_steps, bool), np.zeros((n_steps, 3)),
                         np.zeros(n_steps, bool), np.zeros((n_steps, 3)))
    draw_sensing_into(sensing, rng, draws)
    return draws


def draw_sensing_into(sensing: Sensing, rng: np.random.Generator, out: SensingDraws) -> None:
    """`draw_sensing` into preallocated arrays (a batch's rows); the same draws, bit for bit.

    Parameters
    ----------
    sensing : Sensing
        The fault settings.
    rng : numpy.random.Generator
        The trial's generator.
    out : SensingDraws
        Arrays of one row per control step, written.
    """
    p_start, p_stay = drop_chain(sensing.drop_probability, sensing.drop_burst)
    _draw(rng, p_start, p_stay, sensing.noise_px, sensing.noise_model == "corners",
          sensing.outlier_probability, sensing.outlier_px, out.dropped, out.noise, out.outlier,
          out.outlier_offset)


@compiled_kernel(sys.modules[__name__])
def _draw(rng: Any, p_start: float, p_stay: float, noise_px: float, corners: bool,
          outlier_probability: float, outlier_px: float, dropped: NDArray[np.bool_],
          noise: NDArray[np.float64], outlier: NDArray[np.bool_],
          offset: NDArray[np.float64]) -> None:
    """The draws, in numba (whose Generator gives numpy's streams bit for bit), in this order:
    the drop chain's uniforms, four edge normals a step, the outliers' uniforms, their angles and
    their width factors."""
    n = dropped.shape[0]
    u = rng.random(n)
    state = False
    for k in range(n):  # a Markov chain: each frame depends on the previous one
        state = u[k] < (p_stay if state else p_start)
        dropped[k] = state
    edges = rng.standard_normal((n, 4))
    for k in range(n):
        e0, e1 = edges[k, 0] * noise_px, edges[k, 1] * noise_px
        e2, e3 = edges[k, 2] * noise_px, edges[k, 3] * noise_px
        if corners:
            # Left, right, top, bottom edges: the centre is their mean, the width their
            # difference.
            noise[k, 0], noise[k, 1], noise[k, 2] = 0.5 * (e0 + e1), 0.5 * (e2 + e3), e1 - e0
        else:
            noise[k, 0], noise[k, 1], noise[k, 2] = e0, e1, e2
    o = rng.random(n)
    angle = rng.uniform(0.0, 2.0 * np.pi, n)
    factor = rng.uniform(0.5, 1.5, n)
    for k in range(n):
        outlier[k] = o[k] < outlier_probability
        offset[k, 0] = outlier_px * np.cos(angle[k])
        offset[k, 1] = outlier_px * np.sin(angle[k])
        offset[k, 2] = factor[k]


def occluded(sensing: Sensing, times: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Whether the target is hidden at each time (the scenario's occlusion intervals).

    Parameters
    ----------
    sensing : Sensing
        Holds the intervals [start, end], in seconds.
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
