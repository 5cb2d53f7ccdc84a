"""Validation and factorisation of Gaussian parameters (means and covariances)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidInputError

FloatArray = NDArray[np.float64]

#: Symmetry tolerance, relative to the matrix's largest |entry|.
SYMMETRY_RTOL = 1e-9
#: Smallest eigenvalue allowed, relative to the largest |eigenvalue| (rounding of a PSD matrix).
PSD_RTOL = 1e-9


def as_vector(value: ArrayLike, size: int, name: str) -> FloatArray:
    """``value`` as a finite float vector of length ``size``; InvalidInputError otherwise."""
    v = np.asarray(value, dtype=float)
    if v.shape != (size,):
        raise InvalidInputError(f"must have shape ({size},), got {v.shape}", (name,))
    if not np.all(np.isfinite(v)):
        raise InvalidInputError("must contain only finite numbers", (name,))
    return v


def as_covariance(value: ArrayLike, size: int, name: str) -> FloatArray:
    """``value`` as a symmetric positive semi-definite ``size`` x ``size`` matrix.

    Tolerances are relative to the matrix's own scale, so covariances with entries
    of 1e8 and of 1e-8 are judged alike: asymmetry up to ``SYMMETRY_RTOL`` times the
    largest |entry| is symmetrised away, and eigenvalues down to ``-PSD_RTOL`` times
    the largest eigenvalue are accepted as rounding of a singular matrix.
    """
    c = np.asarray(value, dtype=float)
    if c.shape != (size, size):
        raise InvalidInputError(f"must have shape ({size}, {size}), got {c.shape}", (name,))
    if not np.all(np.isfinite(c)):
        raise InvalidInputError("must contain only finite numbers", (name,))
    scale = float(np.max(np.abs(c))) if c.size else 0.0
    if scale == 0.0:
        return np.zeros((size, size))
    if np.max(np.abs(c - c.T)) > SYMMETRY_RTOL * scale:
        raise InvalidInputError(
            f"must be symmetric (|C - C^T| <= {SYMMETRY_RTOL:g} * max|C|)", (name,)
        )
    c = 0.5 * (c + c.T)
    eig = np.linalg.eigvalsh(c)
    if eig[0] < -PSD_RTOL * max(eig[-1], 0.0) or eig[-1] <= 0:
        raise InvalidInputError(
            f"must be positive semi-definite (smallest eigenvalue {eig[0]:.3g}, largest "
            f"{eig[-1]:.3g}; allowed down to -{PSD_RTOL:g} * largest)",
            (name,),
        )
    return c


def covariance_factor(cov: FloatArray) -> FloatArray:
    """A factor L with L L^T = cov for symmetric PSD ``cov`` (..., n, n), singular allowed.

    Uses the eigen-decomposition (Cholesky fails on singular matrices); negative
    rounding eigenvalues are clipped to zero.
    """
    eig, vec = np.linalg.eigh(cov)
    return vec * np.sqrt(np.clip(eig, 0.0, None))[..., None, :]


def sample_normal(
    mean: FloatArray, cov: FloatArray, size: int, rng: np.random.Generator
) -> FloatArray:
    """``size`` draws (size, n) from N(mean, cov); a singular ``cov`` is fine."""
    z = rng.standard_normal((size, mean.shape[0]))
    return mean + z @ covariance_factor(cov).T
