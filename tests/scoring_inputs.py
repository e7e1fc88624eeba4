"""Small inputs of S6 and S7 shared by the tests of the decision and of the scoring system
(imported as `scoring_inputs`: pytest puts tests/ on the path): a GPIS of a sphere, top-down
hypotheses above it, a network of random weights on small features."""

from __future__ import annotations

import numpy as np
import torch

from vhgrasp.learning.features import FeatureConfig
from vhgrasp.perception.gpis import Gpis
from vhgrasp.grasping.planners import GraspHypothesis
from vhgrasp.learning.scorer import GraspScorer, ScorerConfig, save_checkpoint

TINY_FEATURES = FeatureConfig(grid_size=16, cache_spacing=0.02, cache_margin=0.12, cache_far_factor=2)


def sphere_gpis(centre=(0.66, -0.2, 0.04), radius=0.04, count=80, seed=0) -> Gpis:
    rng = np.random.default_rng(seed)
    directions = rng.normal(size=(count, 3))
    directions[:, 2] = np.abs(directions[:, 2])
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return Gpis.fit(np.asarray(centre) + radius * directions, directions)


def tiny_checkpoint(path, seed=0):
    torch.manual_seed(seed)
    model = GraspScorer(ScorerConfig.for_features(TINY_FEATURES))
    return save_checkpoint(path, model, TINY_FEATURES, extra={"note": "random weights for tests"})


def hypotheses_above(centre=(0.66, -0.2, 0.04), count=6, scores=None):
    """`count` top-down hypotheses above `centre`, each at its own x and height (distinct poses)."""
    out = []
    for i in range(count):
        X = np.eye(4)
        X[:3, :3] = np.diag([1.0, -1.0, -1.0])
        X[:3, 3] = np.asarray(centre) + [0.01 * i - 0.025, 0.0, 0.06 + 0.005 * i]
        out.append(GraspHypothesis(X, planner="surface", score=None if scores is None else scores[i]))
    return out
