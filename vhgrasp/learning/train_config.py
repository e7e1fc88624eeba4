"""The settings of `vhgrasp train` (`TrainConfig`) and the checks of its inputs before any work.

Apart from `vhgrasp.learning.train` (torch, the features, the GPIS) so that `vhgrasp train --help`
and the `vhgrasp` parser import numpy alone.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from vhgrasp.config import SEED_RANGE, ConfigError, check_output_folder, check_ranges, counted
from vhgrasp.learning.feature_config import FeatureConfig
from vhgrasp.learning.network_config import NetworkConfig

CLASS_WEIGHTING = ("auto", "none", "balanced")
# The documented maxima of the counts (BUILD.md, "Limits"): beyond them a run is a mistake
# (a million epochs, a batch larger than a GPU's memory, more threads than any machine).
MAX_EPOCHS = 100_000
MAX_BATCH_SIZE = 65_536
MAX_SAMPLES = 10**9
MAX_THREADS = 1_024
MAX_LOADER_WORKERS = 256


@dataclass(frozen=True)
class TrainConfig:
    """Training settings.

    Args:
        epochs: passes over the training scenes.
        batch_size: samples per optimiser step.
        learning_rate: Adam step size (paper: 1e-4).
        dropout: dropout of the fusion layers (paper: 0.5).
        scenes_per_group: scenes whose samples are shuffled together into batches.
        class_weighting: "auto" (weight positives by (1 - m) / m when the mean label m
            lies outside [0.3, 0.7]), "balanced" (always), "none". See the `vhgrasp.learning.train` docstring.
        max_train_samples: at most this many training samples per epoch (whole scenes in
            a seeded random order until the count is reached); None: all.
        max_val_samples: validation on a fixed seeded subset of this many samples; None: all.
        max_train_scenes: train on the first this many scenes of the training data (in the
            order of its shards; of the joined folders in order), e.g. the 100 k and 300 k
            samples of a learning curve on one dataset; None: all of them.
        validation_fraction: share of objects for validation when one folder is split.
        seed: shuffling, the validation subset, the split and the initial weights.
        extractor_cache: training-scene feature extractors kept (LRU; a few MB each).
        val_extractor_cache: validation-scene extractors kept across epochs. The validation
            subset is read in scene order every epoch, so a cache smaller than the scenes it
            spans keeps none of them to the next epoch (each refitted, ~0.15 s a scene); the
            trainer says so in its log.
        calibration_bins: equal-width bins of the reliability table / ECE.
        feature_config: the features the network is trained on (their grid is the network's input).
        network: the network's layer sizes (default the paper's Fig. 3; configs/networks/ holds
            the candidates, grid24.yaml the shipped network's). A run's network is these layers on
            `feature_config`'s grid; `init_from` and a resumed run must have the same.
        device: "cuda", "cpu" or None (CUDA when present, else CPU).
        cpu_threads: torch threads on the CPU. On a machine shared with other busy
            processes 1 is faster than 2 (measured here with a data generator on both
            cores: 39 against 20 samples/s), on an idle 2-core machine 2 is.
        log_every: batches between progress-bar loss updates.
        ranking_weight: weight of the within-scene pairwise ranking loss added to the BCE
            (see the `vhgrasp.learning.train` docstring); 0: BCE alone.
        ranking_margin: the P_G difference above which a pair of one scene's samples is
            ranked.
        init_from: a scorer checkpoint (`vhgrasp.learning.scorer` format, e.g. a shipped `scorer.pt`) whose
            weights start the run instead of random ones: fine-tuning on new data. Its
            feature settings and network shape must be this run's; the optimiser and the
            epoch count start afresh. None: random initial weights.
        keep_epochs: also write every epoch's checkpoint as epoch_NNN.pt (1-based), not only
            the best one.
        loader_workers: processes that build the feature grids while the network trains
            (`train_data.FeatureWorkers`; the same batches and features as without them); 0:
            built between the steps, in this process.
    """

    epochs: int = counted(10, 1, MAX_EPOCHS)
    batch_size: int = counted(32, 1, MAX_BATCH_SIZE)
    learning_rate: float = 1e-4
    dropout: float = 0.5
    scenes_per_group: int = counted(4, 1, 10_000)
    class_weighting: str = "auto"
    max_train_samples: int | None = counted(None, 1, MAX_SAMPLES)
    max_val_samples: int | None = counted(4096, 1, MAX_SAMPLES)
    max_train_scenes: int | None = counted(None, 1, MAX_SAMPLES)
    validation_fraction: float = 0.2
    seed: int = counted(0, *SEED_RANGE)
    extractor_cache: int = counted(8, 1, 100_000)
    val_extractor_cache: int = counted(512, 1, 100_000)
    calibration_bins: int = counted(10, 1, 1_000)
    feature_config: FeatureConfig = field(default_factory=FeatureConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    device: str | None = None
    cpu_threads: int = counted(2, 1, MAX_THREADS)
    log_every: int = counted(10, 1, 10**9)
    init_from: str | None = None
    ranking_weight: float = 0.0
    ranking_margin: float = 0.2
    keep_epochs: bool = False
    loader_workers: int = counted(0, 0, MAX_LOADER_WORKERS)

    def __post_init__(self) -> None:
        # ConfigError is a ValueError: a bad setting is exit code 2 in `vhgrasp train`.
        check_ranges(self)
        self.network.check_grid(self.feature_config.grid_size)
        if self.class_weighting not in CLASS_WEIGHTING:
            raise ConfigError(f"class_weighting must be one of {CLASS_WEIGHTING}, got {self.class_weighting!r}; "
                              "use one of them")
        if not self.learning_rate > 0:
            raise ConfigError(f"learning_rate must be positive, got {self.learning_rate}; give one above 0")
        if not 0 <= self.dropout < 1:
            raise ConfigError(f"dropout must lie in [0, 1), got {self.dropout}; give one in that range")
        if not (self.ranking_weight >= 0 and 0 <= self.ranking_margin < 1):
            raise ConfigError(f"ranking_weight must be >= 0 and ranking_margin in [0, 1), got "
                              f"{self.ranking_weight} and {self.ranking_margin}; give values in those ranges")
        if not 0 < self.validation_fraction < 1:
            raise ConfigError(f"validation_fraction must lie in (0, 1), got {self.validation_fraction}; give one "
                              "in that range")

    def to_dict(self) -> dict:
        data = dataclasses.asdict(self)
        data["feature_config"] = self.feature_config.to_dict()
        data["network"] = self.network.to_dict()
        return data


def joined_folder_names(text) -> list[str]:
    """The folders of a `--data` or `--val` text: one path or several joined by commas (the one
    rule of both the input check and `train_data.dataset_folders`)."""
    return [folder.strip() for folder in str(text).split(",") if folder.strip()]


def _joined_folders(option: str, text) -> list[str]:
    """The folders of `option` (`joined_folder_names`); ConfigError when none."""
    folders = joined_folder_names(text)
    if not folders:
        raise ConfigError(f"{option} {text!r} names no dataset folder; give a folder of `vhgrasp generate`")
    return folders


def check_train_inputs(*, data: str, out: str | Path, val: str | Path | None = None,
                       init: str | Path | None = None, resume: bool = False) -> None:
    """What `vhgrasp train` can check before torch is imported: the output folder `out` (with
    `resume`, the training state in it), the dataset folders (`data`, comma-separated, and
    `val`, comma-separated too: a manifest.json of the dataset layout, `vhgrasp.learning.dataset.read_manifest`, and
    no entry of a shard's name that is not a file) and the initial checkpoint's file `init`. The
    shards themselves are read (and each broken one named) by
    `vhgrasp.learning.train_data.read_scenes`, the training state and the checkpoint by
    `vhgrasp.learning.train`, before any output is written."""
    from vhgrasp.input_files import file_kind
    from vhgrasp.learning.dataset import read_manifest, shard_files

    check_output_folder(out, "--out")
    folders = [("--data", folder) for folder in _joined_folders("--data", data)]
    if val is not None:
        folders += [("--val", folder) for folder in _joined_folders("--val", val)]
    for option, folder in folders:
        if not Path(folder).is_dir():
            raise ConfigError(f"{option} {folder}: no such dataset folder; make one with `vhgrasp generate --out DIR`")
        read_manifest(folder)
        shard_files(folder)
    if init is not None:
        kind = file_kind(init)
        if kind != "a file":
            what = "no such file" if kind is None else f"{kind}, not a checkpoint file"
            raise ConfigError(f"--init {init} is {what}; give a scorer checkpoint, e.g. models/scorer/scorer.pt")
    if resume:
        state = Path(out) / "last.pt"
        kind = file_kind(state)
        if kind != "a file":
            what = "no training state" if kind is None else f"{kind}, not a training state"
            raise ConfigError(f"--resume: {state} is {what}; start without --resume, or give the --out of the "
                              "run to go on with")
