"""The options of `vhgrasp generate` and the `GenerationConfig` they make over a scenario's
`generation:` section (`vhgrasp.learning.dataset.run_generate` runs it, `apps.scenes` holds the
scenes' work).

The options that a scenario also sets (--seed, --scenes-per-variant, --max-samples-per-scene)
default to None: unset, the scenario's value stands (`generation_config_from_arguments`).
"""

from __future__ import annotations

import argparse
import dataclasses

from apps.argument_types import counted_option, int_in_range, path_argument
from vhgrasp.learning.dataset import MAX_SCENES, GenerationConfig
from vhgrasp.paths import shared_objects_dir

__all__ = ["add_generate_arguments", "generation_config_from_arguments", "scene_config_from_arguments"]

# A scene has 100-600 filtered hypotheses: a larger count labels them all.
MAX_SAMPLES_PER_SCENE = 100_000


def add_generate_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `vhgrasp generate`."""
    default_objects = shared_objects_dir()
    parser.add_argument("--objects", type=path_argument, default=str(default_objects) if default_objects else None,
                        help="mesh folder with index.csv (default: ../shared/objects if present; "
                             "procedural shapes are always included)")
    parser.add_argument("--split", choices=("train", "validation", "all"), default="train",
                        help="objects of ObjectLibrary.split(0.2, seed=0) over procedural + folder names")
    parser.add_argument("--names", default=None,
                        help="comma-separated object names, or a CSV with a 'name' column, instead of --split "
                             "(e.g. the training shapes of `vhgrasp objects --training-shapes`)")
    parser.add_argument("--scenes", type=counted_option(GenerationConfig, "scenes"), default=None,
                        help=f"number of scenes, 1..{MAX_SCENES} (default 100; with --replan-from: the first N of "
                             "DIR's, default all)")
    parser.add_argument("--seed", type=counted_option(GenerationConfig, "seed"), default=None,
                        help="base seed (default: the scenario's generation.seed, which is its random_seed, 0, "
                             "unless set)")
    parser.add_argument("--out", type=path_argument, required=True, help="dataset folder (resumed if it exists)")
    parser.add_argument("--workers", type=counted_option(GenerationConfig, "workers"), default=1,
                        help="local worker processes (default 1)")
    parser.add_argument("--scenes-per-shard", type=counted_option(GenerationConfig, "scenes_per_shard"), default=16,
                        help="scenes per shard file (default 16)")
    parser.add_argument("--scenes-per-variant", type=counted_option(GenerationConfig, "scenes_per_variant"),
                        default=None, help="consecutive scenes sharing one object variant (default: the scenario's "
                                           "generation.scenes_per_variant, 4)")
    parser.add_argument("--replan-from", type=path_argument, default=None, metavar="DIR",
                        help="re-run S4, S5 and the labels on the observations stored in dataset DIR "
                             "(after a hand, planner or label change; no simulation): the scenes, "
                             "objects and seeds are DIR's (--scenes N: its first N), --objects/--split/--seed "
                             "are ignored")
    parser.add_argument("--retouch", action="store_true",
                        help="with --replan-from: redo the touches (S2) on DIR's camera points as well, "
                             "against the true object (after a change to where touches go)")
    parser.add_argument("--relabel", action="store_true",
                        help="with --replan-from: keep DIR's observations and hypotheses and redo only the "
                             "ground-truth labels (after a change to the labels alone)")
    parser.add_argument("--max-samples-per-scene", type=int_in_range(1, MAX_SAMPLES_PER_SCENE), default=None,
                        help="label at most this many of a scene's filtered hypotheses, a random subset "
                             "(default: the scenario's generation.scene.max_samples_per_scene, 200; a scene has "
                             "100-600 of them, and labels cost ~8 ms each against a scene's ~10 s)")
    parser.add_argument("--backend", choices=("local", "ray"), default="local")
    parser.add_argument("--address", default=None, help="Ray cluster address (with --backend ray)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def generation_config_from_arguments(args: argparse.Namespace, generation=None) -> GenerationConfig:
    """The `GenerationConfig` of `vhgrasp generate`: `generation` (the scenario's
    `GenerationSettings`: the plan's seed, touch counts and scenes per variant; None:
    GenerationConfig's defaults, which are the default scenario's) with the options that were
    given put in."""
    plan = {} if generation is None else {"seed": generation.seed, "touches": generation.touches,
                                          "scenes_per_variant": generation.scenes_per_variant}
    plan.update({name: getattr(args, name) for name in ("seed", "scenes_per_variant")
                 if getattr(args, name) is not None})
    return GenerationConfig(out=str(args.out), objects=str(args.objects) if args.objects else None, split=args.split,
                            names=args.names, scenes=args.scenes,
                            replan_from=str(args.replan_from) if args.replan_from else None,
                            scenes_per_shard=args.scenes_per_shard,
                            workers=args.workers, backend=args.backend, address=args.address,
                            progress=not args.no_progress, **plan)


def scene_config_from_arguments(args: argparse.Namespace, scene):
    """The scenario's `SceneConfig` (`scene`) with --max-samples-per-scene put in, where given."""
    if args.max_samples_per_scene is None:
        return scene
    return dataclasses.replace(scene, max_samples_per_scene=args.max_samples_per_scene)
