"""`vhgrasp evaluate --cache DIR`: the scorer-independent part of each observation on disk.

One file per observation (``<object>_<object seed>_<touches>_<crc32 of the key>.pkl``,
`cache_path`): the GPIS, the true mesh and its distance grid, the filtered hypotheses and
S5's report (`vhgrasp.grasping.decision.plan_grasps_on`), the baseline scores and the oracle's labels, as a pickle signed with this user's key
(`vhgrasp.signed_files`: a file someone else put there is not loaded but recomputed),
written atomically (workers share the folder). The file's name keys the observation (the
object, its seed, the touches, the GPIS and S2 settings, the mesh resolution, the run seed
and the station); inside it, `planning_key` and `oracle_key` key what was computed on the
observation, so a hand or planner change re-plans the cached simulation instead of
simulating again. `vhgrasp.evaluation.evaluate` decides what to recompute.
"""

from __future__ import annotations

import dataclasses
import zlib
from pathlib import Path

import numpy as np


def cache_path(cache_dir: Path, name: str, seed: int, touches: int, gpis_config: dict | None,
               config, station_config) -> Path:
    """The file of one observation: object `name` at `seed` with `touches`, observed with
    `gpis_config` (None: observe's default) on `station_config`, under the run's `config`
    (an `EvaluationConfig`: its mesh resolution and seed)."""
    from vhgrasp.perception.exploration import ExplorationConfig
    from vhgrasp.perception.gpis import GpisConfig

    # No recorded settings means observe's default GpisConfig(): the same key. Where the touches
    # go (S2's defaults and the run's touch rule) is part of an observation with touches.
    settings = gpis_config if gpis_config is not None else dataclasses.asdict(GpisConfig())
    exploration = repr(ExplorationConfig(rule=config.touch_rule)) if touches else ""
    # The station (its camera and depth noise, table, robot) makes the observation too.
    key = repr((name, int(seed), int(touches), sorted(settings.items()), config.mesh_resolution, config.seed,
                exploration, station_key(station_config)))
    digest = f"{zlib.crc32(key.encode()):08x}"
    return cache_dir / f"{name}_{seed}_{touches}_{digest}.pkl"


def station_key(station_config) -> str:
    """What of the station keys an observation: `StationConfig.observation_key` (its repr and
    the object's orientation), the repr of any other station description."""
    key = getattr(station_config, "observation_key", None)
    return key() if callable(key) else repr(station_config)


def planning_key(filter_config=None) -> str:
    """What the cached hypotheses and baseline scores depend on besides the observation: the
    hand's grasp frame and open geometry, the planner, S5 (`filter_config`, default the
    evaluation's: `EvaluationConfig.filter`) and baseline settings. (Not the
    ground truth: it is computed afresh for every selection; the oracle's cached labels carry
    their own key, `oracle_key`.)"""
    from vhgrasp.robot import armar6
    from vhgrasp.grasping.baseline import BaselineConfig
    from vhgrasp.grasping.filter_config import FilterConfig
    from vhgrasp.robot.hand import ClosingConfig
    from vhgrasp.grasping.planners import SkeletonPlannerConfig, SurfacePlannerConfig

    # ClosingConfig: how the baseline's kinematic hand closes (its rule at the table included).
    return repr((armar6.GCP_IN_PALM, armar6.FINGERS, armar6.PALM_BOX_SIZE, SurfacePlannerConfig(),
                 SkeletonPlannerConfig(), filter_config or FilterConfig(reachability="none"), BaselineConfig(),
                 ClosingConfig()))


def oracle_key(config) -> str:
    """What the oracle's cached labels depend on besides the hypotheses: the ground truth
    (`EvaluationConfig.ground_truth`) and how its kinematic hand closes."""
    from vhgrasp.robot.hand import ClosingConfig

    # The judge's rule: the hand's default closing, or fingers stopped at the table where asked.
    closing = ClosingConfig(fingers_stop_at_table=True) if config.fingers_stop_at_table else ClosingConfig()
    return repr((config.ground_truth, closing))


def read_prepared(path: Path) -> dict | None:
    """The prepared observation kept at `path`; None when there is none, it was not signed
    with this user's key, or its classes are not this code's (a cache miss)."""
    from vhgrasp.signed_files import read_signed

    if not path.is_file():
        return None
    try:
        prepared = read_signed(path)
    except (ImportError, AttributeError):  # written by code whose classes have moved since: recompute
        return None
    if prepared is None:
        return None
    # A trimesh's cached r-tree does not survive pickling (rays and closest points on the
    # unpickled mesh find nothing): rebuild the mesh from its arrays.
    import trimesh

    truth = prepared["truth"]
    prepared["truth"] = trimesh.Trimesh(np.asarray(truth.vertices), np.asarray(truth.faces), process=False)
    return prepared


def write_prepared(path: Path, prepared: dict) -> None:
    """Keep `prepared` at `path`, signed and written atomically."""
    from vhgrasp.signed_files import write_signed

    write_signed(path, prepared)
