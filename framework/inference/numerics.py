"""Numerical derivatives, the fallback for plugins without analytic ones."""

from __future__ import annotations

from typing import Callable

import numpy as np


def _steps(x: np.ndarray) -> np.ndarray:
    # Central differences: the error is O(h^2) and rounding O(eps / h); h ~ eps^(1/3) * scale
    # balances the two (about 6e-6 relative).
    return np.cbrt(np.finfo(np.float64).eps) * np.maximum(1.0, np.abs(x))


def numerical_gradient(function: Callable[[np.ndarray], np.ndarray],
                       x: np.ndarray) -> np.ndarray:
    """Gradient of a row-wise scalar ``function (N, K) -> (N,)`` by central differences."""
    x = np.asarray(x, dtype=np.float64)
    steps = _steps(x)
    gradient = np.empty_like(x)
    for k in range(x.shape[1]):
        forward, backward = x.copy(), x.copy()
        forward[:, k] += steps[:, k]
        backward[:, k] -= steps[:, k]
        gradient[:, k] = (function(forward) - function(backward)) / (2 * steps[:, k])
    return gradient


def numerical_jacobian(function: Callable[[np.ndarray], np.ndarray],
                       x: np.ndarray) -> np.ndarray:
    """Jacobian ``(N, R, D)`` of a row-wise ``function (N, D) -> (N, R)``."""
    x = np.asarray(x, dtype=np.float64)
    steps = _steps(x)
    columns = []
    for d in range(x.shape[1]):
        forward, backward = x.copy(), x.copy()
        forward[:, d] += steps[:, d]
        backward[:, d] -= steps[:, d]
        columns.append((function(forward) - function(backward)) / (2 * steps[:, d, None]))
    return np.stack(columns, axis=-1)
