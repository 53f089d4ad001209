"""Sensing faults: the drop chain's statistics, the noise models, occlusions, seeding."""

import numpy as np
import pytest

from tiltrack.params import Sensing
from tiltrack.sensing import draw_sensing, drop_chain, occluded


def _bursts(dropped: np.ndarray) -> np.ndarray:
    edges = np.diff(np.concatenate([[0], dropped.astype(int), [0]]))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


@pytest.mark.parametrize(("fraction", "burst"), [(0.1, 1.0), (0.1, 3.0), (0.3, 8.0)])
def test_drop_chain_has_the_asked_fraction_and_burst_length(fraction: float, burst: float) -> None:
    n = 400_000
    draws = draw_sensing(Sensing(drop_probability=fraction, drop_burst=burst), n,
                         np.random.default_rng(3))
    lengths = _bursts(draws.dropped)
    # Standard errors of a two-state Markov chain's mean, with room (4 sigma): bursts are
    # geometric with mean b, so their lengths have sd sqrt(b (b - 1)) < b.
    assert abs(draws.dropped.mean() - fraction) < 4 * np.sqrt(fraction * burst / n) + 1e-3
    assert abs(lengths.mean() - burst) < 4 * burst / np.sqrt(lengths.size) + 1e-3
    p_start, p_stay = drop_chain(fraction, burst)
    assert p_start / (p_start + 1 - p_stay) == pytest.approx(fraction)


def test_corner_noise_spreads_as_the_box_edges_do() -> None:
    draws = draw_sensing(Sensing(noise_px=2.0, noise_model="corners"), 200_000,
                         np.random.default_rng(4))
    sd = draws.noise.std(axis=0)
    np.testing.assert_allclose(sd, [2 / np.sqrt(2), 2 / np.sqrt(2), 2 * np.sqrt(2)], rtol=0.01)
    plain = draw_sensing(Sensing(noise_px=2.0), 200_000, np.random.default_rng(4))
    np.testing.assert_allclose(plain.noise.std(axis=0), 2.0, rtol=0.01)


def test_outliers_are_as_frequent_and_as_far_as_asked() -> None:
    draws = draw_sensing(Sensing(outlier_probability=0.05, outlier_px=30.0), 100_000,
                         np.random.default_rng(5))
    assert abs(draws.outlier.mean() - 0.05) < 0.003
    np.testing.assert_allclose(np.hypot(draws.outlier_offset[:, 0], draws.outlier_offset[:, 1]),
                               30.0)
    assert np.all((draws.outlier_offset[:, 2] >= 0.5) & (draws.outlier_offset[:, 2] <= 1.5))


def test_same_seed_same_draws_other_seed_other_draws() -> None:
    s = Sensing(noise_px=1.0, drop_probability=0.2, drop_burst=2.0, outlier_probability=0.1)
    a = draw_sensing(s, 1000, np.random.default_rng(7))
    b = draw_sensing(s, 1000, np.random.default_rng(7))
    c = draw_sensing(s, 1000, np.random.default_rng(8))
    np.testing.assert_array_equal(a.noise, b.noise)
    np.testing.assert_array_equal(a.dropped, b.dropped)
    assert not np.array_equal(a.noise, c.noise)


def _numpy_draws(s: Sensing, n: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """The faults' layout in numpy's own array draws: all the drop chain's uniforms, then four
    edge normals a step, then the outliers' uniforms, their angles, their width factors."""
    p_start, p_stay = drop_chain(s.drop_probability, s.drop_burst)
    u = rng.random(n)
    dropped, state = np.zeros(n, bool), False
    for k in range(n):
        state = bool(u[k] < (p_stay if state else p_start))
        dropped[k] = state
    e = rng.standard_normal((n, 4)) * s.noise_px
    noise = (np.stack([0.5 * (e[:, 0] + e[:, 1]), 0.5 * (e[:, 2] + e[:, 3]), e[:, 1] - e[:, 0]],
                      axis=1) if s.noise_model == "corners" else e[:, :3])
    outlier = rng.random(n) < s.outlier_probability
    angle, factor = rng.uniform(0.0, 2 * np.pi, n), rng.uniform(0.5, 1.5, n)
    offset = np.stack([s.outlier_px * np.cos(angle), s.outlier_px * np.sin(angle), factor], axis=1)
    return dropped, noise, outlier, offset


@pytest.mark.parametrize("sensing", [
    Sensing(noise_px=0.5, noise_model="corners", drop_probability=0.1, drop_burst=3.0,
            outlier_probability=0.02, outlier_px=40.0),
    Sensing(noise_px=2.0, drop_probability=0.3, drop_burst=1.0, outlier_probability=0.5,
            outlier_px=3.0),
])
def test_the_compiled_draws_are_numpys_streams_bit_for_bit(sensing: Sensing) -> None:
    # The faults of every run (and so the documented studies) are this layout of the trial's
    # stream: the compiled draw must not reorder or redraw them.
    for seed in range(20):
        drawn = draw_sensing(sensing, 3600, np.random.default_rng(seed))
        expected = _numpy_draws(sensing, 3600, np.random.default_rng(seed))
        got = (drawn.dropped, drawn.noise, drawn.outlier, drawn.outlier_offset)
        for mine, numpys in zip(got, expected, strict=True):
            np.testing.assert_array_equal(mine, numpys)


def test_occlusion_intervals_include_their_ends() -> None:
    times = np.array([0.0, 0.99, 1.0, 1.5, 2.0, 2.01, 5.0])
    hidden = occluded(Sensing(occlusions=((1.0, 2.0), (5.0, 6.0))), times)
    np.testing.assert_array_equal(hidden, [False, False, True, True, True, False, True])
