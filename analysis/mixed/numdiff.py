"""Numerical derivatives by central differences with Richardson extrapolation (as R's numDeriv package).

numDeriv's defaults: first step d * |x| (d = 1e-4; 1e-4 itself where x is near 0), halved r = 4 times, the
central differences extrapolated to step 0 (error terms in h², h⁴, ... removed). Accurate to about 1e-10
relative for smooth functions, which is what lmerTest's Satterthwaite df rest on.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def _steps(x: np.ndarray, d: float) -> np.ndarray:
    return np.where(np.abs(x) < 1e-6, d, d * np.abs(x))


def jacobian(fun: Callable[[np.ndarray], np.ndarray], x, d: float = 1e-4, r: int = 4) -> np.ndarray:
    """Jacobian (m, k) of a vector function of k variables at x.

    Examples
    --------
    >>> jacobian(lambda v: np.array([v[0] ** 2 * v[1], np.sin(v[1])]), [1.5, 0.3]).round(10).tolist()
    [[0.9, 2.25], [0.0, 0.9553364891]]
    """
    x = np.asarray(x, dtype=float)
    f0 = np.atleast_1d(fun(x))
    out = np.empty((f0.size, x.size))
    for i, h0 in enumerate(_steps(x, d)):
        table = []
        for j in range(r):
            h = h0 / 2**j
            e = np.zeros_like(x)
            e[i] = h
            table.append((np.atleast_1d(fun(x + e)) - np.atleast_1d(fun(x - e))) / (2 * h))
        for m in range(1, r):
            table = [(4**m * table[j + 1] - table[j]) / (4**m - 1) for j in range(len(table) - 1)]
        out[:, i] = table[0]
    return out


def hessian(fun: Callable[[np.ndarray], float], x, d: float = 1e-4) -> np.ndarray:
    """Hessian of a scalar function by central second differences with steps d * max(|x|, 1) (ordinal's deriv12).

    Examples
    --------
    >>> hessian(lambda v: v[0] ** 2 * v[1] + v[1] ** 3, [1.0, 2.0]).round(6).tolist()
    [[4.0, 2.0], [2.0, 12.0]]
    """
    x = np.asarray(x, dtype=float)
    k = x.size
    h = d * np.maximum(np.abs(x), 1.0)
    f0 = fun(x)
    H = np.empty((k, k))
    eye = np.diag(h)
    for i in range(k):
        fp, fm = fun(x + eye[i]), fun(x - eye[i])
        H[i, i] = (fp - 2 * f0 + fm) / h[i] ** 2
        for j in range(i):
            pp = fun(x + eye[i] + eye[j])
            pm = fun(x + eye[i] - eye[j])
            mp = fun(x - eye[i] + eye[j])
            mm = fun(x - eye[i] - eye[j])
            H[i, j] = H[j, i] = (pp - pm - mp + mm) / (4 * h[i] * h[j])
    return H
