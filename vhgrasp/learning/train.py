"""`vhgrasp train`: fit the S6 grasp scorer on generated scenes (paper section V).

Data (`vhgrasp.learning.train_data`): the scenes of `vhgrasp.learning.dataset` folders, read shard by shard, so
a dataset that is still being generated can be trained on: at the start of every epoch the
folders are scanned again and shards that landed since join in. The split is object-disjoint
(two folders, or one split by object). Features are built on the fly, one FeatureExtractor
per scene in a small LRU cache, and an epoch walks the scenes in a seeded random order in
groups of ``scenes_per_group``: the samples of a group are shuffled together and cut into
batches, so one extractor (a few hundred ms of GPIS evaluation) serves all samples of its scene.

Network: ``TrainConfig.network``'s layer sizes on the grid of ``TrainConfig.feature_config``
(`scorer_config_for`); the default is the paper's Fig. 3, and
configs/networks/ holds the candidates (``vhgrasp train --config configs/networks/grid24.yaml``: the
shipped network's, chosen by the network study of docs/results.md).

Loss: ``BCEWithLogitsLoss`` with the ground-truth P_G as a soft target (the
network predicts P_G, not only success). When the mean label lies outside
[0.3, 0.7] (``class_weighting="auto"``), the positive term gets the weight
w = (1 - m) / m (clipped to [0.1, 10]), so rare successes count as much as
the failures. For a soft target y the weighted loss is minimised by the logit
log(w) + logit(y): the weighting shifts every logit by log(w) and keeps the
ranking. The trainer therefore subtracts log(w) from the last layer's bias in
every checkpoint it writes and evaluates, so the shipped network outputs
calibrated P_G again (the calibration is measured, not assumed: ECE below).

Ranking (``ranking_weight`` > 0): S7 takes the best-scored hypothesis of ONE scene, so what
counts is the order within a scene, which the pooled loss and AUC reward only in part (the
shipped model: pooled AUC 0.956 on the 1-touch evaluation observations, within a scene 0.897
on average). The option adds RankNet's pairwise logistic loss over the pairs of a batch from
the same scene whose P_G differ by more than ``ranking_margin``: softplus(z_worse - z_better),
times the weight. The batches already hold several samples of each of a few scenes
(``scenes_per_group``), so there are pairs in every batch.

Metrics per epoch (`vhgrasp.learning.train_metrics`) on the validation set (a fixed, seeded subset of
at most ``max_val_samples``): BCE loss (unweighted, against P_G), ROC AUC of P_G for success,
expected calibration error over ``calibration_bins`` bins with the reliability table, and the
within-scene AUC.

Output folder: ``last.pt`` (the resumable training state: weights, Adam state,
epoch, RNG states, history; written atomically after every epoch),
``best.pt`` (the checkpoint format of ``vhgrasp.learning.scorer`` of the epoch with the
lowest validation loss, carrying the data description and metrics),
``history.json``, ``learning_curves.png`` and ``calibration.png``; with
``--keep-epochs`` also ``epoch_NNN.pt`` (every epoch's checkpoint, e.g. for
``vhgrasp average``, which averages their weights).
``--resume`` continues from ``last.pt`` at the next epoch with the saved
state; an interrupted epoch is redone from its start.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import platform
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import torch

from vhgrasp.atomic import atomic_open, atomic_save_figure, atomic_write_text
from vhgrasp.grasping.success import SUCCESS_THRESHOLD
from vhgrasp.learning.scorer import (
    GraspScorer, ScorerConfig, default_device, grids_tensor, load_checkpoint, save_checkpoint,
)
from vhgrasp.learning.train_config import TrainConfig
from vhgrasp.learning.train_data import (
    FeatureWorkers, SceneFeatures, SceneTable, TrainingDataError, dataset_folders, load_tables, shard_paths,
)
from vhgrasp.learning.train_metrics import bce_with_soft_targets, calibration, roc_auc, within_scene_auc
from vhgrasp.messages import abbreviate

TRAIN_STATE_FORMAT = "vhgrasp-train-state"
TRAIN_STATE_VERSION = 1


# ---------------------------------------------------------------------------
# Training
# ---------------------------------------------------------------------------


def within_scene_ranking_loss(logits: torch.Tensor, targets: torch.Tensor, scenes: torch.Tensor,
                              margin: float) -> torch.Tensor:
    """RankNet's pairwise logistic loss over the pairs of one scene whose targets differ by more
    than `margin`: the mean of softplus(z_worse - z_better); 0 (with a gradient) when no pair
    qualifies. Pairs from different scenes are ignored: S7 never compares them."""
    better = (targets[:, None] - targets[None, :]) > margin
    pairs = better & (scenes[:, None] == scenes[None, :])
    if not bool(pairs.any()):
        return logits.sum() * 0.0
    difference = logits[:, None] - logits[None, :]
    return torch.nn.functional.softplus(-difference[pairs]).mean()


def positive_weight(labels: np.ndarray, mode: str) -> float:
    """The BCE weight of the positive term (see the module docstring)."""
    mean = float(np.mean(labels)) if len(labels) else 0.5
    if mode == "none" or (mode == "auto" and 0.3 <= mean <= 0.7):
        return 1.0
    mean = min(max(mean, 1e-6), 1 - 1e-6)
    return float(np.clip((1 - mean) / mean, 0.1, 10.0))


@dataclass
class EpochMetrics:
    epoch: int
    train_loss: float
    train_samples: int
    val_loss: float
    val_auc: float
    val_ece: float
    val_samples: int
    seconds: float
    train_samples_per_second: float
    calibration: dict
    val_scene_auc: float = float("nan")
    train_ranking_loss: float = 0.0


@dataclass
class TrainResult:
    out_dir: Path
    history: list[dict]
    best_epoch: int
    best_checkpoint: Path
    last_state: Path


def _epoch_groups(table: SceneTable, config: TrainConfig, epoch: int) -> list[list[np.ndarray]]:
    """The epoch's batches of sample indices, in groups: scenes in a seeded order, taken
    `config.scenes_per_group` at a time, their samples shuffled together and cut into batches."""
    rng = np.random.default_rng([config.seed, epoch, 7])
    order = rng.permutation(table.num_scenes)
    by_scene = np.argsort(table.sample_scene, kind="stable")
    starts = np.searchsorted(table.sample_scene[by_scene], np.arange(table.num_scenes + 1))
    budget = config.max_train_samples if config.max_train_samples is not None else table.num_samples
    used, groups = 0, []
    for g in range(0, len(order), config.scenes_per_group):
        if used >= budget:
            break
        group = np.concatenate([by_scene[starts[s]:starts[s + 1]] for s in order[g:g + config.scenes_per_group]])
        group = group[rng.permutation(len(group))][: budget - used]
        used += len(group)
        groups.append([group[b:b + config.batch_size] for b in range(0, len(group), config.batch_size)])
    return groups


def _epoch_batches(table: SceneTable, config: TrainConfig, epoch: int) -> Iterator[np.ndarray]:
    """The epoch's batches of sample indices in training order (`_epoch_groups`, flattened)."""
    for group in _epoch_groups(table, config, epoch):
        yield from group


def _feature_batches(table: SceneTable, features: SceneFeatures, workers: FeatureWorkers | None,
                     config: TrainConfig, epoch: int) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(batch, grids, codes) of the epoch in training order: from the worker processes when
    there are any, else built here."""
    if workers is not None:
        yield from workers.batches(_epoch_groups(table, config, epoch))
        return
    for batch in _epoch_batches(table, config, epoch):
        yield (batch, *features.features(batch))


def _validation_subset(table: SceneTable, config: TrainConfig) -> np.ndarray:
    indices = np.arange(table.num_samples)
    if config.max_val_samples is not None and table.num_samples > config.max_val_samples:
        rng = np.random.default_rng([config.seed, 11])
        indices = np.sort(rng.choice(table.num_samples, config.max_val_samples, replace=False))
    # Grouped by scene so each extractor is built once per evaluation.
    return indices[np.argsort(table.sample_scene[indices], kind="stable")]


def predict_logits(model: GraspScorer, features: SceneFeatures, samples: np.ndarray, device: torch.device,
                   batch_size: int = 64, logit_shift: float = 0.0) -> np.ndarray:
    """Logits (minus `logit_shift`) of the given samples in eval mode."""
    model.eval()
    out = np.empty(len(samples))
    with torch.inference_mode():
        for start in range(0, len(samples), batch_size):
            chunk = samples[start:start + batch_size]
            grids, codes = features.features(chunk)
            grids_t = grids_tensor(grids, device)
            logits = model(grids_t, torch.from_numpy(codes).to(device))
            out[start:start + len(chunk)] = logits.double().cpu().numpy() - logit_shift
    return out


def _calibrated_copy(model: GraspScorer, logit_shift: float) -> GraspScorer:
    """A CPU copy of the model whose last bias is lowered by `logit_shift` (undoes class weighting)."""
    copy = GraspScorer(model.config)
    copy.load_state_dict({k: v.detach().cpu() for k, v in model.state_dict().items()})
    with torch.no_grad():
        copy.fusion[-1].bias -= logit_shift
    return copy.eval()


def train(data: str | os.PathLike, out_dir: str | os.PathLike, config: TrainConfig = TrainConfig(),
          val: str | os.PathLike | None = None, resume: bool = False, progress: bool = True,
          allow_object_overlap: bool = False, log: Callable[[str], None] = print) -> TrainResult:
    """Train the grasp scorer; see the module docstring for data, split, loss, metrics and files.

    Args:
        data: the training dataset folder (or the folder to split by object when `val` is None).
        out_dir: where last.pt, best.pt, history.json and the PNGs go.
        config: the settings.
        val: the validation dataset folder (objects disjoint from `data`'s).
        resume: continue from out_dir/last.pt (the same settings are required).
        progress: show tqdm bars.
        allow_object_overlap: accept objects present in both folders.
        log: where one line per epoch goes.
    """
    threads = torch.get_num_threads()
    try:
        return _train(data, out_dir, config, val, resume, progress, allow_object_overlap, log)
    finally:
        torch.set_num_threads(threads)  # the setting is process-wide: give it back


def _train(data, out_dir, config: TrainConfig, val, resume: bool, progress: bool, allow_object_overlap: bool,
           log: Callable[[str], None]) -> TrainResult:
    from tqdm.auto import tqdm

    out = Path(out_dir)
    data, val = dataset_folders(data), (Path(val) if val is not None else None)
    device = torch.device(config.device) if config.device else default_device()
    state_path, best_path = out / "last.pt", out / "best.pt"
    # The training state first (a file, read in a moment), then the data (all its shards).
    state = read_train_state(state_path, device, config) if resume else None
    train_table, val_table = load_tables(data, val, config, allow_object_overlap)
    if device.type == "cpu":
        torch.set_num_threads(max(1, int(config.cpu_threads)))

    torch.manual_seed(config.seed)
    scorer_config = scorer_config_for(config)
    # channels_last_3d, the layout the feature grids are written in: oneDNN's 3D convolutions
    # take it without a transposing copy (1.3-1.5x per network step on this project's CPU).
    model = GraspScorer(scorer_config).to(device=device, memory_format=torch.channels_last_3d)
    if config.init_from and not resume:  # on resume, last.pt holds the weights
        _load_initial_weights(model, config)
        log(f"initial weights from {config.init_from}")
    optimizer = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    history: list[dict] = []
    start_epoch, best_loss, best_epoch = 0, math.inf, -1
    if state is not None:
        try:
            model.load_state_dict(state["model"])
            optimizer.load_state_dict(state["optimizer"])
            torch.set_rng_state(state["torch_rng"].cpu())
            if device.type == "cuda" and state.get("cuda_rng") is not None:
                torch.cuda.set_rng_state(state["cuda_rng"].cpu())
        except (KeyError, TypeError, ValueError, RuntimeError) as error:
            raise TrainingDataError(f"--resume: the state in {state_path} does not fit this network "
                                    f"({type(error).__name__}: {str(error)[:100]}); {_NEW_RUN}") from None
        history = list(state["history"])
        start_epoch, best_loss, best_epoch = int(state["epoch"]) + 1, float(state["best_loss"]), int(state["best_epoch"])
        log(f"resuming after epoch {start_epoch - 1} from {state_path}")
    out.mkdir(parents=True, exist_ok=True)  # after every input was read: a refused run leaves no folder

    weight = positive_weight(train_table.sample_label, config.class_weighting)
    if resume:  # the objective must not change when shards landed since
        weight = float(state.get("positive_weight", weight))
    log(f"train: {train_table.num_samples} samples, {train_table.num_scenes} scenes, "
        f"{len(train_table.objects())} objects; validation: {val_table.num_samples} samples, "
        f"{len(val_table.objects())} objects; positive weight {weight:.3g}; device {device}")

    # Extractors live across epochs (rebuilt only when the data is rescanned).
    train_features = SceneFeatures(train_table, config.feature_config, config.extractor_cache)
    val_features = SceneFeatures(val_table, config.feature_config, config.val_extractor_cache)
    # Feature workers (config.loader_workers) build the batches ahead while the network trains.
    workers = (FeatureWorkers(train_table, config.feature_config, config.extractor_cache, config.loader_workers)
               if config.loader_workers > 0 else None)
    val_samples = _validation_subset(val_table, config)  # fixed until a rescan changes the table
    val_scenes = len(np.unique(val_table.sample_scene[val_samples]))
    if val_scenes > config.val_extractor_cache:
        log(f"validation spans {val_scenes} scenes, more than val_extractor_cache {config.val_extractor_cache}: "
            "each epoch refits their features (raise it to keep them)")
    # The epochs' plots need matplotlib. Imported here, before the first epoch's state is on
    # disk: a SIGTERM raised inside its C extension's initialisation (ft2font, a second under
    # load) aborts the interpreter at exit instead of unwinding to the one-line interrupt.
    _import_plotting()
    with workers if workers is not None else contextlib.nullcontext():
        for epoch in range(start_epoch, config.epochs):
            started = time.perf_counter()
            if epoch > start_epoch:  # shards may have landed since: rescan
                if len(shard_paths(data)) != len(train_table.shards) or (
                        val is not None and len(shard_paths(val)) != len(val_table.shards)):
                    old_val_shards = val_table.shards
                    train_table, val_table = load_tables(data, val, config, allow_object_overlap)
                    val_samples = _validation_subset(val_table, config)
                    train_features = SceneFeatures(train_table, config.feature_config, config.extractor_cache)
                    if workers is not None:
                        workers.set_table(train_table)
                    if val is None or val_table.shards != old_val_shards:
                        val_features = SceneFeatures(val_table, config.feature_config, config.val_extractor_cache)
                    log(f"rescanned: train {train_table.num_samples} samples, validation {val_table.num_samples}")
            # The weight is fixed per run's first epoch data: recomputing it would change the objective.
            pos_weight = torch.tensor(weight, device=device)
            loss_fn = torch.nn.BCEWithLogitsLoss(pos_weight=pos_weight)
            model.train()
            total, ranking_total, count = 0.0, 0.0, 0
            expected = min(train_table.num_samples, config.max_train_samples or train_table.num_samples)
            bar = tqdm(total=expected, desc=f"epoch {epoch + 1}/{config.epochs}", unit="sample",
                       disable=not progress, leave=False)
            compute_time = 0.0
            for step, (batch, grids, codes) in enumerate(
                    _feature_batches(train_table, train_features, workers, config, epoch)):
                tick = time.perf_counter()
                grids_t = grids_tensor(grids, device)
                codes_t = torch.from_numpy(codes).to(device)
                target = torch.from_numpy(train_table.sample_label[batch].astype(np.float32)).to(device)
                optimizer.zero_grad(set_to_none=True)
                logits = model(grids_t, codes_t)
                bce = loss_fn(logits, target)
                loss = bce
                if config.ranking_weight > 0:
                    scenes_t = torch.from_numpy(train_table.sample_scene[batch].astype(np.int64)).to(device)
                    ranking = within_scene_ranking_loss(logits, target, scenes_t, config.ranking_margin)
                    loss = bce + config.ranking_weight * ranking
                    ranking_total += float(ranking.detach()) * len(batch)
                loss.backward()
                optimizer.step()
                compute_time += time.perf_counter() - tick
                total += float(bce.detach()) * len(batch)
                count += len(batch)
                bar.update(len(batch))
                if step % config.log_every == 0:
                    bar.set_postfix(loss=f"{total / count:.4f}")
            bar.close()
            train_seconds = time.perf_counter() - started

            shift = math.log(weight)
            logits = predict_logits(model, val_features, val_samples, device, logit_shift=shift)
            labels = val_table.sample_label[val_samples]
            probabilities = 1.0 / (1.0 + np.exp(-logits))
            reliability = calibration(probabilities, labels, config.calibration_bins)
            metrics = EpochMetrics(
                epoch=epoch, train_loss=total / max(count, 1), train_samples=count,
                val_loss=bce_with_soft_targets(logits, labels), val_auc=roc_auc(labels >= SUCCESS_THRESHOLD, logits),
                val_ece=reliability.ece, val_samples=len(val_samples), seconds=time.perf_counter() - started,
                train_samples_per_second=count / max(train_seconds, 1e-9), calibration=reliability.as_dict(),
                val_scene_auc=within_scene_auc(labels >= SUCCESS_THRESHOLD, logits, val_table.sample_scene[val_samples]),
                train_ranking_loss=ranking_total / max(count, 1))
            record = dataclasses.asdict(metrics)
            record["train_data"] = train_table.describe()
            record["val_data"] = val_table.describe()
            record["compute_seconds"] = compute_time
            history.append(record)
            ranked = f" + ranking {metrics.train_ranking_loss:.4f}" if config.ranking_weight > 0 else ""
            log(f"epoch {epoch + 1}/{config.epochs}: train loss {metrics.train_loss:.4f}{ranked} ({count} samples, "
                f"{metrics.train_samples_per_second:.1f}/s), val loss {metrics.val_loss:.4f}, "
                f"AUC {metrics.val_auc:.3f} (within scenes {metrics.val_scene_auc:.3f}), ECE {metrics.val_ece:.3f} ({len(val_samples)} samples), "
                f"{metrics.seconds:.0f} s")

            extra = _checkpoint_extra(record, config, weight, train_table, val_table, device)
            if config.keep_epochs:
                save_checkpoint(epoch_checkpoint_path(out, epoch), _calibrated_copy(model, shift), config.feature_config,
                                extra=extra)
            if metrics.val_loss < best_loss:
                best_loss, best_epoch = metrics.val_loss, epoch
                save_checkpoint(best_path, _calibrated_copy(model, shift), config.feature_config, extra=extra)
            state = {
                "format": TRAIN_STATE_FORMAT, "version": TRAIN_STATE_VERSION, "epoch": epoch,
                "model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
                "optimizer": optimizer.state_dict(), "torch_rng": torch.get_rng_state(),
                "cuda_rng": torch.cuda.get_rng_state() if device.type == "cuda" else None,
                "history": history, "best_loss": best_loss, "best_epoch": best_epoch,
                "train_config": config.to_dict(), "positive_weight": weight,
            }
            with atomic_open(state_path, "wb") as handle:
                torch.save(state, handle)
            atomic_write_text(out / "history.json", json.dumps(history, indent=1, default=_json_default))
            plot_learning_curves(history, out / "learning_curves.png")
            plot_reliability(metrics.calibration, out / "calibration.png", title=f"epoch {epoch + 1}")
    if best_epoch < 0:
        raise TrainingDataError(f"{out}: no epoch was run (epochs={config.epochs}, already done?)")
    return TrainResult(out_dir=out, history=history, best_epoch=best_epoch, best_checkpoint=best_path,
                       last_state=state_path)


def _setting_differences(saved: dict, mine: dict, prefix: str = "") -> dict:
    """{setting: (saved, now)} of the settings that differ; a group (the network, the features) by
    its own fields, so that a changed layer is named, not the whole group."""
    differences = {}
    for key in sorted(set(saved) | set(mine)):
        a, b = saved.get(key), mine.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            differences.update(_setting_differences(a, b, f"{prefix}{key}."))
        elif a != b:
            differences[prefix + key] = (a, b)
    return differences


def scorer_config_for(config: TrainConfig) -> ScorerConfig:
    """The network a run trains: `config.network`'s layers on the grids of `config.feature_config`,
    with the run's dropout and learning rate."""
    return ScorerConfig.for_features(config.feature_config, **config.network.layers(), dropout=config.dropout,
                                     learning_rate=config.learning_rate)


_NEW_RUN = "train without --resume into a new --out"
# What `_train` writes into last.pt after every epoch, checked ahead of its use
# (`vhgrasp.config.check_layout`, the check of the YAML settings).
_STATE_LAYOUT = {"format": str, "version": int, "epoch": int, "model": dict, "optimizer": dict, "history": list,
                 "best_epoch": int, "train_config": dict, "positive_weight": float}


def read_train_state(path: Path, device: torch.device, config: TrainConfig) -> dict:
    """The training state of `--resume` (last.pt), its layout checked and made with `config`'s
    settings (what may change on a resume aside); TrainingDataError naming the file and what is
    wrong (missing, truncated, another kind of file, another version or settings) otherwise.
    torch.load with weights_only=True: tensors and plain values, nothing in the file runs code."""
    from vhgrasp.config import check_layout
    from vhgrasp.input_files import file_kind

    if file_kind(path) != "a file":
        raise TrainingDataError(f"--resume: no training state {path}; start without --resume")
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except Exception as error:  # torch raises many types for a bad file
        raise TrainingDataError(f"--resume: {path} is not a readable training state (truncated, or another kind of "
                                f"file: {type(error).__name__}); {_NEW_RUN}") from None
    if not isinstance(state, dict) or state.get("format") != TRAIN_STATE_FORMAT or state.get("version") != \
            TRAIN_STATE_VERSION:
        raise TrainingDataError(f"--resume: {path} is not a vhgrasp training state of version {TRAIN_STATE_VERSION} "
                                f"(a scorer checkpoint goes to --init); {_NEW_RUN}")
    check_layout(state, _STATE_LAYOUT, f"--resume: {path} is a damaged training state", TrainingDataError, _NEW_RUN)
    best_loss = state.get("best_loss")
    if isinstance(best_loss, bool) or not isinstance(best_loss, (int, float)) or not isinstance(
            state.get("torch_rng"), torch.Tensor):
        raise TrainingDataError(f"--resume: {path} is a damaged training state (its best_loss or torch_rng); "
                                f"{_NEW_RUN}")
    # Where and how long it runs may change on resume; what it learns may not.
    free = ("epochs", "device", "cpu_threads", "keep_epochs", "loader_workers", "extractor_cache",
            "val_extractor_cache")
    saved = {k: v for k, v in {**TrainConfig().to_dict(), **state["train_config"]}.items() if k not in free}
    mine = {k: v for k, v in config.to_dict().items() if k not in free}
    if saved != mine:
        diff = _setting_differences(saved, mine)
        raise TrainingDataError(f"--resume with other settings than {path} was made with: "
                                f"{abbreviate(diff, 120)} (saved vs now); use the same settings or a new --out")
    return state


def epoch_checkpoint_path(out_dir: str | os.PathLike, epoch: int) -> Path:
    """Where `keep_epochs` writes the checkpoint of `epoch` (0-based; the name is 1-based)."""
    return Path(out_dir) / f"epoch_{epoch + 1:03d}.pt"


def _load_initial_weights(model: GraspScorer, config: TrainConfig) -> None:
    """`config.init_from`'s weights into `model`; refused, naming both, when the features or the
    network shape differ."""
    initial, _, meta = load_checkpoint(config.init_from, expected_feature_config=config.feature_config)
    # Dropout and the learning rate are this run's to choose; the layer sizes are not.
    shape = dataclasses.replace(meta["scorer_config"], dropout=model.config.dropout,
                                learning_rate=model.config.learning_rate)
    if shape != model.config:
        theirs, mine = shape.to_dict(), model.config.to_dict()
        listed = ", ".join(f"{k} {theirs[k]} vs {mine[k]}" for k in mine if theirs[k] != mine[k])
        raise TrainingDataError(f"--init {config.init_from}: its network has other layers (checkpoint vs this run: "
                                f"{listed}); start from random weights or train its network (--config)")
    model.load_state_dict(initial.state_dict())


def _json_default(value):
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _checkpoint_extra(record: dict, config: TrainConfig, weight: float, train_table: SceneTable,
                      val_table: SceneTable, device: torch.device) -> dict:
    plain = json.loads(json.dumps({
        "epoch": record["epoch"] + 1,
        "metrics": {k: record[k] for k in ("val_loss", "val_auc", "val_ece", "val_samples", "train_loss")},
        "calibration": record["calibration"],
        "train_config": config.to_dict(),
        "positive_weight": weight,
        "train_data": train_table.describe(),
        "val_data": val_table.describe(),
        "gpis_config": train_table.manifest.get("gpis_config", {}),
        "dataset_manifest": {k: v for k, v in train_table.manifest.items() if k != "objects"},
        "device": str(device), "host": platform.node(),
    }, default=_json_default))
    # JSON has no NaN: keep numbers plain for torch.load(weights_only=True).
    return plain


def _import_plotting():
    """matplotlib.pyplot on the Agg backend (files only, no display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_learning_curves(history: list[dict], path: Path) -> None:
    """Training / validation loss and validation AUC per epoch as a PNG."""
    plt = _import_plotting()

    epochs = [h["epoch"] + 1 for h in history]
    fig, (ax_loss, ax_auc) = plt.subplots(1, 2, figsize=(9, 3.5))
    ax_loss.plot(epochs, [h["train_loss"] for h in history], "o-", label="train (weighted BCE)")
    ax_loss.plot(epochs, [h["val_loss"] for h in history], "s-", label="validation BCE")
    ax_loss.set_xlabel("epoch")
    ax_loss.set_ylabel("loss")
    ax_loss.legend()
    ax_auc.plot(epochs, [h["val_auc"] for h in history], "o-", color="tab:green", label="AUC")
    if any("val_scene_auc" in h for h in history):
        ax_auc.plot(epochs, [h.get("val_scene_auc", float("nan")) for h in history], "^-", color="tab:olive",
                    label="AUC within scenes")
    ax_auc.plot(epochs, [h["val_ece"] for h in history], "s-", color="tab:red", label="ECE")
    ax_auc.set_xlabel("epoch")
    ax_auc.set_ylim(0, 1)
    ax_auc.legend()
    ax_auc.set_title("validation")
    fig.tight_layout()
    atomic_save_figure(fig, path, dpi=100)
    plt.close(fig)


def plot_reliability(calibration_dict: dict, path: Path, title: str = "") -> None:
    """The reliability diagram (mean true P_G against mean predicted per bin)."""
    plt = _import_plotting()

    predicted = [np.nan if v is None else v for v in calibration_dict["mean_predicted"]]
    true = [np.nan if v is None else v for v in calibration_dict["mean_true"]]
    fig, ax = plt.subplots(figsize=(4, 4))
    ax.plot([0, 1], [0, 1], "k:", lw=1)
    ax.plot(predicted, true, "o-")
    ax.set_xlabel("predicted P_G")
    ax.set_ylabel("ground-truth P_G")
    ax.set_title(f"{title}  ECE {calibration_dict['ece']:.3f}")
    fig.tight_layout()
    atomic_save_figure(fig, path, dpi=100)
    plt.close(fig)


def run_train(config: TrainConfig, data: str | Path, out: str | Path, *, val: str | Path | None = None,
              resume: bool = False, progress: bool = True, allow_object_overlap: bool = False) -> int:
    """`vhgrasp train`: `train` with the best epoch's line printed; returns the exit code."""
    result = train(data, out, config, val=val, resume=resume, progress=progress,
                   allow_object_overlap=allow_object_overlap)
    best = result.history[[h["epoch"] for h in result.history].index(result.best_epoch)]
    print(f"best epoch {result.best_epoch + 1}: val loss {best['val_loss']:.4f}, AUC {best['val_auc']:.3f}, "
          f"ECE {best['val_ece']:.3f}; checkpoint {result.best_checkpoint}")
    return 0
