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


def _nearest_rotation(rows) -> np.ndarray:
    u, _, vt = np.linalg.svd(np.array(rows))  # the rotation nearest to 3-decimal rows
    return u @ vt


def lift_grasp(rotation_rows, position) -> np.ndarray:
    """X_WG of a grasp S7 selected in the paper-kind lift, given (rounded) relative to its object
    moved to the world origin on the table."""
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = _nearest_rotation(rotation_rows), position
    return X


# A 4.6 cm ball (the plum) from above its side, and a 13 x 11 x 3 cm box lying flat (the milk-rice
# box): both held by the simulated lift, both below P_G 0.8 with the fingers stopped at the table.
PLUM_GRASP = lift_grasp([[0.507, 0.621, -0.598], [0.751, -0.659, -0.049], [-0.424, -0.424, -0.8]],
                        [0.0125, 0.0006, 0.0389])
MILK_RICE_GRASP = lift_grasp([[0.612, 0.707, -0.355], [0.612, -0.707, -0.354], [-0.501, 0.0, -0.865]],
                             [0.0208, -0.0072, 0.031])
