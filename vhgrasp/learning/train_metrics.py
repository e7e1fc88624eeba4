"""The scorer's validation metrics (numpy only): ROC AUC, within-scene AUC, calibration, BCE.

`vhgrasp.learning.train` reports them per epoch on the validation set: the BCE loss against the
ground-truth P_G (`bce_with_soft_targets`), the ROC AUC of P_G for success (`roc_auc`; success:
ground truth P_G >= 0.8), the expected calibration error over equal-width bins with the
reliability table (`calibration`), and the mean over validation scenes with both classes of
the AUC among that scene's samples (`within_scene_auc`: the order S7 chooses by).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def roc_auc(positive: np.ndarray, scores: np.ndarray) -> float:
    """Area under the ROC curve: P(score of a random positive > score of a random negative).

    Ties count one half (the Mann-Whitney U statistic with average ranks).

    Args:
        positive: (N,) booleans (or 0/1), the true classes.
        scores: (N,) the scores ranking them.
    Returns:
        The AUC in [0, 1], or NaN when one class is missing.
    """
    positive = np.asarray(positive).astype(bool).ravel()
    scores = np.asarray(scores, dtype=float).ravel()
    if positive.shape != scores.shape:
        raise ValueError(f"roc_auc: {positive.shape[0]} labels but {scores.shape[0]} scores")
    if not np.all(np.isfinite(scores)):
        raise ValueError("roc_auc: scores contain NaN or inf")
    n_pos = int(positive.sum())
    n_neg = positive.size - n_pos
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    order = np.argsort(scores, kind="mergesort")
    sorted_scores = scores[order]
    ranks = np.empty(scores.size)
    # Average rank (1-based) of each group of tied scores.
    starts = np.flatnonzero(np.r_[True, sorted_scores[1:] != sorted_scores[:-1]])
    ends = np.r_[starts[1:], scores.size]
    average = (starts + ends + 1) / 2.0
    ranks[order] = np.repeat(average, ends - starts)
    u = ranks[positive].sum() - n_pos * (n_pos + 1) / 2.0
    return float(u / (n_pos * n_neg))


@dataclass
class Calibration:
    """Reliability table of predicted against true P_G.

    Attributes:
        edges: (B + 1,) bin edges on the predicted probability, 0..1.
        counts: (B,) samples per bin.
        mean_predicted: (B,) mean prediction per bin (NaN for empty bins).
        mean_true: (B,) mean ground-truth P_G per bin (NaN for empty bins).
        ece: expected calibration error, sum over bins of count / N x |predicted - true|.
    """

    edges: np.ndarray
    counts: np.ndarray
    mean_predicted: np.ndarray
    mean_true: np.ndarray
    ece: float

    def as_dict(self) -> dict:
        clean = lambda a: [None if not np.isfinite(v) else float(v) for v in a]  # noqa: E731
        return {"edges": self.edges.tolist(), "counts": self.counts.astype(int).tolist(),
                "mean_predicted": clean(self.mean_predicted), "mean_true": clean(self.mean_true),
                "ece": float(self.ece)}


def calibration(predicted: np.ndarray, true: np.ndarray, bins: int = 10) -> Calibration:
    """Reliability bins and the expected calibration error (ECE).

    Args:
        predicted: (N,) predicted probabilities in [0, 1].
        true: (N,) the true values in [0, 1] (ground-truth P_G, or 0/1 outcomes).
        bins: equal-width bins over [0, 1]; a prediction of exactly 1 goes to the last.
    """
    predicted = np.asarray(predicted, dtype=float).ravel()
    true = np.asarray(true, dtype=float).ravel()
    if predicted.shape != true.shape:
        raise ValueError(f"calibration: {predicted.size} predictions but {true.size} true values")
    if int(bins) != bins or bins < 1:
        raise ValueError(f"calibration: bins must be a positive integer, got {bins!r}")
    if predicted.size and (not np.all(np.isfinite(predicted)) or predicted.min() < 0 or predicted.max() > 1):
        raise ValueError("calibration: predictions must be finite probabilities in [0, 1]")
    edges = np.linspace(0.0, 1.0, int(bins) + 1)
    index = np.clip(np.searchsorted(edges, predicted, side="right") - 1, 0, int(bins) - 1)
    counts = np.bincount(index, minlength=int(bins)).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_predicted = np.bincount(index, weights=predicted, minlength=int(bins)) / counts
        mean_true = np.bincount(index, weights=true, minlength=int(bins)) / counts
    filled = counts > 0
    ece = float((counts[filled] / predicted.size * np.abs(mean_predicted[filled] - mean_true[filled])).sum()) \
        if predicted.size else float("nan")
    return Calibration(edges, counts, mean_predicted, mean_true, ece)


def within_scene_auc(positive: np.ndarray, scores: np.ndarray, scenes: np.ndarray) -> float:
    """The mean over scenes of the ROC AUC among each scene's samples (scenes with one class
    only are left out): how well the scores order the hypotheses S7 chooses among. NaN when
    no scene has both classes."""
    positive, scores, scenes = np.asarray(positive, bool), np.asarray(scores, float), np.asarray(scenes)
    per_scene = [roc_auc(positive[mask], scores[mask]) for mask in (scenes == s for s in np.unique(scenes))]
    values = [value for value in per_scene if not np.isnan(value)]  # roc_auc: NaN for one class
    return float(np.mean(values)) if values else float("nan")


def bce_with_soft_targets(logits: np.ndarray, targets: np.ndarray) -> float:
    """Mean binary cross-entropy of logits against targets in [0, 1] (numerically stable)."""
    x = np.asarray(logits, dtype=float)
    y = np.asarray(targets, dtype=float)
    return float(np.mean(np.maximum(x, 0) - x * y + np.log1p(np.exp(-np.abs(x)))))
