"""Grasp poses shared by the tests of the hand, the baseline and S7 (imported as `grasp_frames`:
pytest puts tests/ on the path)."""

from __future__ import annotations

import numpy as np


def top_down(height: float, xy=(0.0, 0.0)) -> np.ndarray:
    """G's z (approach) pointing down, G's x along world x, origin at (xy, height)."""
    X = np.eye(4)
    X[:3, :3] = np.diag([1.0, -1.0, -1.0])
    X[:3, 3] = [xy[0], xy[1], height]
    return X
