"""sig(z)^p = sign(z) |z|^p, element-wise, with an optional boundary layer.

Inside the layer |z| < delta the function is replaced by its chord z * delta^(p-1), which
is continuous at |z| = delta and Lipschitz; delta = 0 is the paper's exact function.
"""
from __future__ import annotations

import numpy as np


def sig(z: np.ndarray, p: float, delta: float = 0.0) -> np.ndarray:
    a = np.abs(z)
    if delta > 0.0:
        return np.where(a < delta, z * delta ** (p - 1.0), np.sign(z) * a ** p)
    return np.sign(z) * a ** p


def dsig(z: np.ndarray, p: float, delta: float = 0.0, floor: float = 1e-3) -> np.ndarray:
    """d sig(z)^p / dz. The exact derivative p|z|^(p-1) is singular at 0: |z| is floored at
    ``floor`` outside the boundary layer; inside it the chord's slope delta^(p-1) is used."""
    a = np.abs(z)
    out = p * np.maximum(a, floor) ** (p - 1.0)
    if delta > 0.0:
        out = np.where(a < delta, delta ** (p - 1.0), out)
    return out
