"""S6: the grasp-scoring network of Fig. 3, its checkpoints and batched scoring.

Architecture (paper Fig. 3; the figure's conv(d, s, f) numbers are not
legible, so the grid branch follows VoxNet, Maturana & Scherer 2015, which
was designed for exactly a 32^3 occupancy-like grid):

* pose branch: the 12-value pose code -> FC(64) -> FC(64), leaky ReLU;
* grid branch: the (C=2, 32, 32, 32) voxel grid -> conv(5, 2, 32) ->
  conv(3, 1, 32) -> max-pool 2 (no padding: 32 -> 14 -> 12 -> 6, so
  32 * 6^3 = 6912 features), leaky ReLU (slope 0.1, as VoxNet);
* fusion: both concatenated -> dropout -> FC(128) -> dropout -> FC(1), and a
  sigmoid gives the success probability P_G.

``GraspScorer.forward`` returns the *logit*; training should use
``torch.nn.BCEWithLogitsLoss`` on it (numerically safer than a sigmoid followed
by BCE), and :meth:`GraspScorer.probability` / :func:`score` apply the
sigmoid. Dropout 0.5 and a learning rate of 1e-4 are the paper's.

Checkpoints (:func:`save_checkpoint`, :func:`load_checkpoint`) are a
``torch.save`` dict written atomically that carries a format tag and version,
the :class:`FeatureConfig` the network was trained with, the
:class:`ScorerConfig`, the weights, and free metadata; loading refuses
checkpoints whose feature settings differ from the ones expected.
"""

from __future__ import annotations

import dataclasses
import datetime
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import nn

from vhgrasp.robot import armar6
from vhgrasp.atomic import atomic_open
from vhgrasp.learning.features import POSE_CODE_SIZE, FeatureConfig, FeatureError, scene_extractor
from vhgrasp.learning.network_config import pooled_size
from vhgrasp.learning.scorer_names import DEFAULT_CHECKPOINT
from vhgrasp.messages import abbreviate

CHECKPOINT_FORMAT = "vhgrasp-grasp-scorer"
CHECKPOINT_FORMAT_VERSION = 1
HOW_TO_GET_A_CHECKPOINT = "train one with `vhgrasp train` or use the shipped models/scorer/"


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used (corrupted, wrong format or version)."""


class CheckpointNotFoundError(CheckpointError, FileNotFoundError):
    """No checkpoint at the given path."""


class FeatureConfigMismatchError(CheckpointError):
    """The checkpoint was trained with other feature settings than expected."""


@dataclass(frozen=True)
class ScorerConfig:
    """Shape and training defaults of the network.

    Args:
        grid_size: voxels per grid edge; must equal FeatureConfig.grid_size.
        in_channels: channels per voxel; must equal len(FeatureConfig.channels).
        pose_size: length of the pose code (3x4 = 12).
        pose_hidden: widths of the two fully connected pose layers.
        conv1: (kernel size d, stride s, filters f) of the first 3D conv.
        conv2: (d, s, f) of the second 3D conv.
        pool: max-pooling window (and stride) after the second conv.
        fusion_hidden: width of the first fusion layer (the second gives 1).
        dropout: dropout rate before each fusion layer (paper: 0.5).
        leaky_slope: negative slope of the leaky ReLUs (VoxNet: 0.1).
        learning_rate: default Adam learning rate for the trainer (paper: 1e-4).
    """

    grid_size: int = 32
    in_channels: int = 2
    pose_size: int = POSE_CODE_SIZE
    pose_hidden: tuple[int, int] = (64, 64)
    conv1: tuple[int, int, int] = (5, 2, 32)
    conv2: tuple[int, int, int] = (3, 1, 32)
    pool: int = 2
    fusion_hidden: int = 128
    dropout: float = 0.5
    leaky_slope: float = 0.1
    learning_rate: float = 1e-4

    def __post_init__(self) -> None:
        for name in ("pose_hidden", "conv1", "conv2"):
            object.__setattr__(self, name, tuple(int(v) for v in getattr(self, name)))
        if len(self.pose_hidden) != 2 or len(self.conv1) != 3 or len(self.conv2) != 3:
            raise ValueError("pose_hidden needs 2 widths and conv1 / conv2 need (kernel, stride, filters)")
        positive = [self.grid_size, self.in_channels, self.pose_size, self.pool, self.fusion_hidden]
        if min(positive + list(self.pose_hidden) + list(self.conv1) + list(self.conv2)) < 1:
            raise ValueError(f"ScorerConfig sizes must be positive integers: {self}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        if not self.learning_rate > 0:
            raise ValueError(f"learning_rate must be positive, got {self.learning_rate}")
        if self.pooled_size < 1:
            raise ValueError(
                f"grid_size {self.grid_size} is too small for conv1 {self.conv1}, conv2 {self.conv2} "
                f"and pool {self.pool}; use a larger grid"
            )

    @property
    def pooled_size(self) -> int:
        """Voxels per edge after conv1, conv2 and the max-pool (no padding)."""
        return pooled_size(self.grid_size, self.conv1, self.conv2, self.pool)

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> "ScorerConfig":
        from vhgrasp.config import dataclass_from_dict

        return dataclass_from_dict(cls, data, ValueError)

    @classmethod
    def for_features(cls, feature_config: FeatureConfig, **overrides) -> "ScorerConfig":
        """The default network for grids made with `feature_config`."""
        return cls(grid_size=feature_config.grid_size, in_channels=feature_config.num_channels, **overrides)


class GraspScorer(nn.Module):
    """The Fig. 3 network: (grids (B, C, n, n, n), pose codes (B, 12)) -> logits (B,)."""

    def __init__(self, config: ScorerConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or ScorerConfig()
        # In place: the activations of the 3D convolutions are the largest
        # tensors of a forward pass (35 MB for 100 grids), and a copy of them
        # cost 17 % of a CPU forward pass (torch profiler).
        act = lambda: nn.LeakyReLU(config.leaky_slope, inplace=True)  # noqa: E731
        d1, s1, f1 = config.conv1
        d2, s2, f2 = config.conv2
        self.grid_branch = nn.Sequential(
            nn.Conv3d(config.in_channels, f1, kernel_size=d1, stride=s1),
            act(),
            nn.Conv3d(f1, f2, kernel_size=d2, stride=s2),
            # Pool, then activate: the same values as activate-then-pool (a
            # leaky ReLU is increasing, so it commutes with max), on 1/pool^3
            # of the voxels. The module indices, and so checkpoints, are unchanged.
            nn.MaxPool3d(config.pool),
            act(),
            nn.Flatten(),
        )
        h1, h2 = config.pose_hidden
        self.pose_branch = nn.Sequential(
            nn.Linear(config.pose_size, h1), act(), nn.Linear(h1, h2), act()
        )
        grid_features = f2 * config.pooled_size**3
        self.fusion = nn.Sequential(
            nn.Dropout(config.dropout),
            nn.Linear(grid_features + h2, config.fusion_hidden),
            act(),
            nn.Dropout(config.dropout),
            nn.Linear(config.fusion_hidden, 1),
        )

    def forward(self, grids: torch.Tensor, pose_codes: torch.Tensor) -> torch.Tensor:
        fused = torch.cat([self.grid_branch(grids), self.pose_branch(pose_codes)], dim=1)
        return self.fusion(fused).squeeze(1)

    def probability(self, grids: torch.Tensor, pose_codes: torch.Tensor) -> torch.Tensor:
        """P_G in [0, 1]."""
        return torch.sigmoid(self(grids, pose_codes))

    def parameter_count(self) -> int:
        return sum(p.numel() for p in self.parameters())


def default_device() -> torch.device:
    """CUDA when present, else the CPU."""
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def cpu_has_fast_bfloat16() -> bool:
    """Whether this CPU multiplies bfloat16 matrices natively (Intel AMX)."""
    try:
        return bool(torch._C._cpu._init_amx()) and bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):  # other torch builds / architectures
        return False


PRECISIONS = ("auto", "float32", "bfloat16")


def grids_tensor(grids: np.ndarray, device: torch.device) -> torch.Tensor:
    """Feature grids (N, C, n, n, n) as the network's input on `device`, in channels_last_3d.

    The grids' strides are kept: channel-last ones (`FeatureExtractor.extract`'s layout) make the
    conversion free. torch cannot take negative strides (a reversed view) nor other dtypes than
    float32 here: those are copied first."""
    if grids.dtype != np.float32 or min(grids.strides) < 0:
        grids = np.ascontiguousarray(grids, dtype=np.float32)
    return torch.from_numpy(grids).to(device).contiguous(memory_format=torch.channels_last_3d)


def score(
    model: GraspScorer,
    grids: np.ndarray,
    pose_codes: np.ndarray,
    batch_size: int = 64,
    device: torch.device | str | None = None,
    precision: str = "auto",
) -> np.ndarray:
    """Success probabilities P_G for feature batches, in eval mode.

    Moves `model` to `device` (default: CUDA when present, else CPU) and
    switches it to eval mode (dropout off).

    Args:
        grids: (N, C, n, n, n) from FeatureExtractor.extract.
        pose_codes: (N, 12).
        batch_size: samples per forward pass (64: on 2 CPU cores 3-10 % faster than 256,
            interleaved in one process, as the activations of fewer grids stay in cache).
        device: where to run; default CUDA when present, else CPU.
        precision: "float32"; "bfloat16" (autocast: the convolutions run in
            bfloat16, about twice as fast on a CPU with AMX; P_G changes by
            about 1e-3); "auto" (default): bfloat16 on a CPU with native
            bfloat16 (AMX), float32 elsewhere (CUDA included).
    Returns:
        (N,) float64 in [0, 1].
    """
    cfg = model.config
    grids = np.asarray(grids)
    pose_codes = np.asarray(pose_codes)
    n = cfg.grid_size
    if grids.ndim != 5 or grids.shape[1:] != (cfg.in_channels, n, n, n):
        raise FeatureError(
            f"grids have shape {grids.shape}; this network takes (N, {cfg.in_channels}, {n}, {n}, {n})"
        )
    if pose_codes.shape != (len(grids), cfg.pose_size):
        raise FeatureError(f"pose_codes have shape {pose_codes.shape}; expected ({len(grids)}, {cfg.pose_size})")
    for name, array in (("grids", grids), ("pose_codes", pose_codes)):
        if not np.all(np.isfinite(array)):
            bad = np.flatnonzero(~np.isfinite(array.reshape(len(array), -1)).all(axis=1))
            raise FeatureError(f"{name} of samples {bad[:10].tolist()} contain NaN or inf; refusing to score them")
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    device = torch.device(device) if device is not None else default_device()
    if precision == "auto":
        precision = "bfloat16" if device.type == "cpu" and cpu_has_fast_bfloat16() else "float32"
    # channels_last_3d lets oneDNN use its fast 3D convolution on the CPU.
    model.to(device=device, memory_format=torch.channels_last_3d)
    model.eval()
    out = np.empty(len(grids))
    with torch.inference_mode(), torch.autocast(
        device.type, dtype=torch.bfloat16, enabled=precision == "bfloat16"
    ):
        for start in range(0, len(grids), batch_size):
            g = grids_tensor(grids[start : start + batch_size], device)
            p = torch.from_numpy(np.ascontiguousarray(pose_codes[start : start + batch_size], dtype=np.float32))
            probability = model.probability(g, p.to(device))
            out[start : start + len(g)] = probability.double().cpu().numpy()
    return out


# -- checkpoints -------------------------------------------------------------


def save_checkpoint(
    path: str | os.PathLike,
    model: GraspScorer,
    feature_config: FeatureConfig,
    scorer_config: ScorerConfig | None = None,
    extra: dict | None = None,
) -> Path:
    """Write the network with its settings atomically (temporary file + os.replace).

    Args:
        path: the checkpoint file (its folder is created).
        model: the network; its weights are stored on the CPU.
        feature_config: the feature settings the network was trained with.
        scorer_config: the network shape (default: model.config).
        extra: metadata stored as given (plain Python values: numbers,
            strings, lists, dicts), e.g. epoch, metrics, data description.
    """
    scorer_config = scorer_config or model.config
    if scorer_config != model.config:
        raise ValueError(f"scorer_config {scorer_config} does not describe the model ({model.config})")
    if scorer_config.grid_size != feature_config.grid_size or scorer_config.in_channels != feature_config.num_channels:
        raise FeatureError(
            f"network takes {scorer_config.in_channels} x {scorer_config.grid_size}^3 grids but the "
            f"feature config makes {feature_config.num_channels} x {feature_config.grid_size}^3"
        )
    extra = dict(extra or {})
    _check_plain(extra, "extra")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_FORMAT_VERSION,
        "feature_config": feature_config.to_dict(),
        "scorer_config": scorer_config.to_dict(),
        "grasp_frame_in_palm": [float(v) for v in armar6.GCP_IN_PALM],
        "state_dict": {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()},
        "meta": {
            "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "torch_version": str(torch.__version__),
            "parameter_count": model.parameter_count(),
            "extra": extra,
        },
    }
    with atomic_open(path, "wb") as handle:
        torch.save(payload, handle)
    return path


def _check_plain(value, where: str) -> None:
    """Checkpoints are read with torch.load(weights_only=True): plain values only."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return
    if isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            _check_plain(item, f"{where}[{i}]")
        return
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                raise ValueError(f"checkpoint metadata {where} has a non-string key {key!r}")
            _check_plain(item, f"{where}[{key!r}]")
        return
    raise ValueError(
        f"checkpoint metadata {where} is a {type(value).__name__}; store plain numbers, strings, "
        "lists and dicts (e.g. float(x), array.tolist())"
    )


def load_checkpoint(
    path: str | os.PathLike,
    map_location: torch.device | str | None = "cpu",
    expected_feature_config: FeatureConfig | None = None,
) -> tuple[GraspScorer, FeatureConfig, dict]:
    """Load a network saved by :func:`save_checkpoint`.

    Args:
        path: the checkpoint file.
        map_location: where the weights go (as for torch.load).
        expected_feature_config: if given, the checkpoint's feature settings
            must equal it, else FeatureConfigMismatchError names both.
    Returns:
        (model in eval mode, the feature config it was trained with, meta);
        meta holds "scorer_config", "format_version", "created_utc",
        "torch_version", "parameter_count" and "extra" (what was saved).
    Raises:
        CheckpointNotFoundError, CheckpointError, FeatureConfigMismatchError.
    """
    payload, path = _read_payload(path, map_location)
    version = payload["format_version"]
    try:
        feature_config = FeatureConfig.from_dict(payload["feature_config"])
        scorer_config = ScorerConfig.from_dict(payload["scorer_config"])
    except (KeyError, TypeError, ValueError) as error:
        raise CheckpointError(f"{path} is damaged or incomplete ({type(error).__name__}: {error}); "
                              f"{HOW_TO_GET_A_CHECKPOINT}") from error
    # The network's input must be what its features make: a mismatch would load and fail
    # only when the first grasp is scored.
    if (scorer_config.grid_size, scorer_config.in_channels) != (feature_config.grid_size, feature_config.num_channels):
        raise CheckpointError(
            f"{path} is inconsistent: its network takes {scorer_config.in_channels} x {scorer_config.grid_size}^3 "
            f"grids but its feature settings make {feature_config.num_channels} x {feature_config.grid_size}^3; "
            f"{HOW_TO_GET_A_CHECKPOINT}")
    try:
        model = GraspScorer(scorer_config)
        model.load_state_dict(payload["state_dict"])
    except (KeyError, TypeError, ValueError, RuntimeError) as error:
        raise CheckpointError(f"{path}: its weights do not fit its network {scorer_config} "
                              f"({type(error).__name__}: {str(error)[:200]}); {HOW_TO_GET_A_CHECKPOINT}") from error
    # The grids are centred on the grasp frame G and the pose input is G's pose: a network
    # learnt for another G (armar6.GCP_IN_PALM) scores the wrong part of the hand's view.
    trained_frame = payload.get("grasp_frame_in_palm")
    if trained_frame is None or not np.allclose(np.asarray(trained_frame, float), armar6.GCP_IN_PALM, atol=1e-9):
        raise CheckpointError(
            f"{path} was trained for the grasp frame at {trained_frame if trained_frame is not None else 'an unrecorded place'}"
            f" in the palm, this hand's is {list(armar6.GCP_IN_PALM)} (armar6.GCP_IN_PALM); retrain with "
            "`vhgrasp train` on data generated (or `vhgrasp generate --replan-from`) with this hand")
    if expected_feature_config is not None and feature_config != expected_feature_config:
        diffs = feature_config.differences(expected_feature_config)
        listed = "; ".join(f"{k}: checkpoint {a!r} vs expected {b!r}" for k, (a, b) in diffs.items())
        raise FeatureConfigMismatchError(
            f"{path} was trained with other feature settings ({listed}); use features made with the "
            "checkpoint's FeatureConfig or retrain with `vhgrasp train`"
        )
    if isinstance(map_location, (str, torch.device)):  # dicts / callables only remap storages
        model.to(map_location)
    model.eval()
    meta = dict(payload.get("meta", {}))
    meta["scorer_config"] = scorer_config
    meta["format_version"] = version
    return model, feature_config, meta


# What a checkpoint holds (`save_checkpoint`), checked ahead of building anything of it: the
# same layout check (`vhgrasp.config.check_layout`, the one of the YAML settings) for every
# command that reads a network, so a field of the wrong type is named, not a TypeError
# somewhere later. Entries not named here (free metadata) are not checked.
def _payload_layouts() -> tuple[dict, dict, dict]:
    from vhgrasp.perception.gpis import GpisConfig

    payload = {"format": str, "format_version": int, "feature_config": FeatureConfig, "scorer_config": ScorerConfig,
               "grasp_frame_in_palm": tuple[float, float, float], "state_dict": dict, "meta": dict}
    meta = {"created_utc": str, "torch_version": str, "parameter_count": int, "extra": dict}
    extra = {"epoch": int, "metrics": dict, "calibration": dict, "train_config": dict, "positive_weight": float,
             "train_data": dict, "val_data": dict, "gpis_config": GpisConfig, "dataset_manifest": dict,
             "device": str, "host": str, "averaged_from": list[dict]}
    return payload, meta, extra


def _read_payload(path: str | os.PathLike, map_location) -> tuple[dict, Path]:
    """The checkpoint's dict, its layout checked (`_payload_layouts`); CheckpointError naming
    the file and the fault otherwise. torch.load with weights_only=True: tensors and plain
    values only, nothing in the file runs code."""
    from vhgrasp.config import check_layout
    from vhgrasp.input_files import file_kind

    path = Path(path)
    kind = file_kind(path)
    if kind is None:
        raise CheckpointNotFoundError(f"no scorer checkpoint at {path}; {HOW_TO_GET_A_CHECKPOINT}")
    if kind != "a file":
        raise CheckpointError(f"{path} is {kind}, not a checkpoint file; give the path of a .pt file")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as error:  # torch raises many types for a bad file
        raise CheckpointError(
            f"{path} is not a readable scorer checkpoint (truncated, or another kind of file: "
            f"{type(error).__name__}); {HOW_TO_GET_A_CHECKPOINT}") from error
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path} is not a vhgrasp scorer checkpoint; {HOW_TO_GET_A_CHECKPOINT}")
    version = payload.get("format_version")
    if version != CHECKPOINT_FORMAT_VERSION:
        raise CheckpointError(
            f"{path} has checkpoint format version {abbreviate(version)}, this code reads version "
            f"{CHECKPOINT_FORMAT_VERSION}; retrain with `vhgrasp train` or use the matching vhgrasp version")
    payload_layout, meta_layout, extra_layout = _payload_layouts()
    damaged = f"{path} is a damaged checkpoint"
    check_layout(payload, payload_layout, damaged, CheckpointError, HOW_TO_GET_A_CHECKPOINT)
    check_layout(payload.get("meta", {}), meta_layout, f"{damaged}, its meta", CheckpointError,
                 HOW_TO_GET_A_CHECKPOINT)
    check_layout(payload.get("meta", {}).get("extra", {}), extra_layout, f"{damaged}, its meta.extra",
                 CheckpointError, HOW_TO_GET_A_CHECKPOINT)
    return payload, path


def untrained_note(path: str | os.PathLike, meta: dict) -> str | None:
    """A warning for a checkpoint whose metadata records no training (no epoch, not an
    average of trained ones): its network may hold random weights, its scores noise."""
    extra = meta.get("extra", {})
    if "epoch" in extra or extra.get("averaged_from"):
        return None
    return (f"{path} records no training epoch: its network may hold random weights and its scores are then "
            "noise; use a checkpoint of `vhgrasp train` (e.g. models/scorer/scorer.pt)")


def average_checkpoints(paths: list[str | os.PathLike], out: str | os.PathLike) -> Path:
    """One checkpoint whose weights are the mean of the given checkpoints' weights.

    Why: the epochs of one run (or a model and the epochs of its fine-tuning: networks from
    one starting point, whose weights lie in one basin) each rank a scene's best candidates a
    little differently, and S7's choice turns on those few hundredths; their mean weights
    smooth that out at the cost of one network (stochastic weight averaging, Izmailov et al.
    2018; "model soups", Wortsman et al. 2022). Averaging unrelated networks (trained from
    other random weights) does not work and is not detected here.

    The members must share the feature settings, the network's layer sizes, the grasp
    frame (`load_checkpoint` checks it) and, where recorded, the GPIS settings of their
    training data (`extra["gpis_config"]`, which the evaluation reconstructs with); else
    CheckpointError / FeatureConfigMismatchError names what differs. The output records
    its members (path, epoch, metrics) under `extra["averaged_from"]`.
    """
    paths = [Path(p) for p in paths]
    if len(paths) < 2:
        raise CheckpointError(f"averaging needs at least two checkpoints, got {len(paths)}; give two or more")
    loaded = [load_checkpoint(p) for p in paths]
    first_model, first_features, first_meta = loaded[0]
    def layers(config: ScorerConfig) -> ScorerConfig:  # dropout and learning rate are training's, not shape
        return dataclasses.replace(config, dropout=first_model.config.dropout,
                                   learning_rate=first_model.config.learning_rate)

    shape = first_model.config
    gpis_configs = {}
    for path, (model, features, meta) in zip(paths, loaded):
        if features != first_features:
            listed = "; ".join(f"{k}: {a!r} vs {b!r}" for k, (a, b) in first_features.differences(features).items())
            raise FeatureConfigMismatchError(f"{paths[0]} and {path} were trained with other feature settings "
                                             f"({listed}); average checkpoints of one feature setting only")
        if layers(model.config) != shape:
            raise CheckpointError(f"{paths[0]} and {path} have other layer sizes ({first_model.config} vs "
                                  f"{model.config}); their weights cannot be averaged")
        recorded = meta.get("extra", {}).get("gpis_config")
        if recorded is not None:
            gpis_configs[str(path)] = recorded
    if len({repr(sorted(c.items())) for c in gpis_configs.values()}) > 1:
        names = ", ".join(gpis_configs)
        raise CheckpointError(f"the checkpoints were trained on data with other GPIS settings ({names}); "
                              "average checkpoints trained on one kind of data")
    states = [model.state_dict() for model, _, _ in loaded]
    averaged = GraspScorer(first_model.config)
    averaged.load_state_dict({key: torch.stack([state[key].float() for state in states]).mean(0).to(value.dtype)
                              for key, value in states[0].items()})
    members = []
    for path, (_, _, meta) in zip(paths, loaded):
        extra = meta.get("extra", {})
        members.append({"path": str(path), "epoch": extra.get("epoch"), "metrics": extra.get("metrics"),
                        "train_data": (extra.get("train_data") or {}).get("folder")})
    extra = {"averaged_from": members}
    if gpis_configs:
        extra["gpis_config"] = next(iter(gpis_configs.values()))
    return save_checkpoint(out, averaged, first_features, extra=extra)


class DnnScorer:
    """The shipped (or a given) network as a scorer of grasp poses on one GPIS.

    Args:
        checkpoint: a checkpoint of `vhgrasp.learning.scorer.save_checkpoint` (default the shipped
            models/scorer/scorer.pt). A missing or mismatched file raises
            CheckpointNotFoundError / FeatureConfigMismatchError, which say what to do.
        expected_feature_config: refuse a checkpoint trained with other feature settings.
        device: where the network runs (default CUDA when present, else CPU).
        precision: `score`'s ("auto": bfloat16 only on a CPU with AMX; "bfloat16" forces it, about
            twice as fast on this project's AVX2 CPUs too, at P_G changes of about 1e-4; the
            decisions it changes on stored observations are counted by
            `scripts/compare_decisions.py run --precision bfloat16`).
    """

    def __init__(self, checkpoint: str | Path = DEFAULT_CHECKPOINT,
                 expected_feature_config: FeatureConfig | None = None, device: str | None = None,
                 precision: str = "auto"):
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}; use one of them")
        self.precision = precision
        self.device = device or str(default_device())
        self.checkpoint = Path(checkpoint)
        self.model, self.feature_config, self.meta = load_checkpoint(
            self.checkpoint, map_location=self.device, expected_feature_config=expected_feature_config)

    @property
    def gpis_config(self) -> dict | None:
        """The GpisConfig (as a dict) of the training data, if the checkpoint records it."""
        return self.meta.get("extra", {}).get("gpis_config")

    def score_poses(self, gpis, X_WG: np.ndarray) -> np.ndarray:
        """P_G of (N, 4, 4) grasp poses on `gpis` (features as in training), (N,)."""
        X_WG = np.asarray(X_WG, float).reshape(-1, 4, 4)
        if len(X_WG) == 0:
            return np.zeros(0)
        extractor = scene_extractor(gpis, gpis.observed_points, self.feature_config)
        out = np.empty(len(X_WG))
        for start in range(0, len(X_WG), 256):  # 256 grids are ~64 MB
            grids, codes = extractor.extract(X_WG[start:start + 256])
            out[start:start + len(grids)] = score(self.model, grids, codes, device=self.device,
                                                  precision=self.precision)
        return out

    def score_hypotheses(self, gpis, hypotheses: Sequence) -> np.ndarray:
        from vhgrasp.grasping.planners import stack_poses

        return self.score_poses(gpis, stack_poses(list(hypotheses)))
