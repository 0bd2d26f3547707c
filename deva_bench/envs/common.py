"""Small pieces every deva-bench suite env shares: action validation."""
from __future__ import annotations

import numpy as np


def checked_action(action, shape: tuple[int, ...]) -> np.ndarray:
    """The action as float64 of ``shape``; ValueError on a wrong shape or NaN/inf."""
    a = np.asarray(action, dtype=np.float64).reshape(-1)
    if a.shape != tuple(shape):
        raise ValueError(f"action has shape {np.shape(action)}, expected {tuple(shape)}")
    if not np.all(np.isfinite(a)):
        raise ValueError("action contains NaN or inf")
    return a
