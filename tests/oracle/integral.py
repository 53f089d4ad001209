"""Integral action for eq. 12 that leaves eq. 9 untouched when the model is exact.

With the law's nominal model the errors should obey dX_e/dt = -Lambda X_e (eq. 9), Lambda =
diag(rho_i beta_i). A model mismatch adds a rate delta (eq. 15-16): dX_e/dt = -Lambda X_e -
delta. The residual I(t) = X_e(t) - X_e(t0) + Lambda int X_e dt is the integral of
dX_e/dt + Lambda X_e, so it stays exactly zero under eq. 9 and integrates -delta otherwise.
The correction sigma = sigma0 - k_I I enters the law as a set-point shift X_f - sigma / Lambda,
which adds -sigma to B_i u; then dsigma/dt = -k_I (sigma - delta): sigma tracks delta with rate
k_I and the errors obey dX_e/dt = -Lambda X_e + (sigma - delta) -> 0, with closed-loop poles
at -rho_i beta_i and -k_I.

Under the zero-order hold the sampled errors decay as a^k, a = exp(-rho_i beta_i dt), so the
sampled residual uses (1 - a) / dt in place of rho_i beta_i; it stays at the O(dt^2) level of
the hold's own gap when the model is exact.

The tests' numpy oracle of the compiled `tiltrack.control.laws` (design notes, sec. 5).
"""

import numpy as np
from numpy.typing import NDArray

__all__ = ["integral_correction", "sampled_rates"]


def sampled_rates(rates: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
    """(1 - exp(-rho_i beta_i dt)) / dt: the per-second decay of eq. 9 sampled every dt.

    Parameters
    ----------
    rates : ndarray, shape (..., 3)
        rho_i beta_i [1/s].
    dt : float
        Control period [s].

    Returns
    -------
    ndarray, shape (..., 3)
        [1/s]; tends to rho_i beta_i as dt -> 0.
    """
    return np.asarray(-np.expm1(-np.asarray(rates, float) * dt) / dt, dtype=np.float64)


def integral_correction(
    errors: NDArray[np.float64],
    reference_errors: NDArray[np.float64],
    error_sum: NDArray[np.float64],
    sigma0: NDArray[np.float64],
    rates: NDArray[np.float64],
    integral_rate: NDArray[np.float64],
    dt: float,
) -> NDArray[np.float64]:
    """sigma = sigma0 - k_I (X_e - X_e(t0) + Lambda_dt sum X_e dt) [px/s].

    Parameters
    ----------
    errors : ndarray, shape (..., 3)
        X_e now [px].
    reference_errors : ndarray, shape (..., 3)
        X_e when the integration started (t0) [px].
    error_sum : ndarray, shape (..., 3)
        sum of X_e dt over the steps since t0, this one excluded [px s].
    sigma0 : ndarray, shape (..., 3)
        sigma at t0 (kept across a pause of the law, for a bumpless restart) [px/s].
    rates : ndarray, shape (..., 3)
        rho_i beta_i [1/s].
    integral_rate : ndarray, shape (...)
        k_I [1/s].
    dt : float
        Control period [s].

    Returns
    -------
    ndarray, shape (..., 3)
        sigma; the law's set point becomes X_f - sigma / (rho_i beta_i).
    """
    residual = errors - reference_errors + sampled_rates(rates, dt) * error_sum
    return np.asarray(sigma0 - np.asarray(integral_rate)[..., None] * residual, dtype=np.float64)
