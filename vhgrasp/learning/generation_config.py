"""What the training scenes of `vhgrasp generate` are made of: `GenerationSettings`, a
scenario's `generation:` section (the plan's seed, touch counts and object variants), and
`SceneConfig`, how each scene is made (its placement, S4 and S5, the labels).

Here, apart from `vhgrasp.learning.dataset` (the format and the runner, which the `vhgrasp`
parser imports with numpy alone), because these settings hold the planners', the filter's, the
GPIS's and the hand's dataclasses; `apps.scenes` makes the scenes with them. Where the scenes
go and how they run (the folder, the workers, the backend) is `dataset.GenerationConfig`'s.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from vhgrasp.config import SEED_RANGE, ConfigError, check_ranges, counted
from vhgrasp.grasping.filtering import FilterConfig
from vhgrasp.grasping.planners import SkeletonPlannerConfig, SurfacePlannerConfig
from vhgrasp.grasping.success import PoseUncertainty
from vhgrasp.learning.dataset import MAX_CONTACTS, MAX_SCENES, TOUCHES_RANGE
from vhgrasp.perception.gpis import GpisConfig
from vhgrasp.robot.hand import ClosingConfig

__all__ = ["GenerationSettings", "SceneConfig"]


@dataclass(frozen=True)
class SceneConfig:
    """How a training scene is made (recorded in the dataset manifest).

    Args:
        xy_jitter: the object rests uniformly within +-this of the station's `object_xy` (m).
        mesh_resolution: marching-cubes resolution of the GPIS 0-level mesh the planners use.
        max_samples_per_scene: at most this many filtered hypotheses are labelled per scene.
        surface_planner: the surface planner of the training scenes (the pipeline's: 128
            points; a scene's fixed costs, the simulation, the GPIS and its mesh, the object's
            distance grid, dominate, so the samples per scene cost little).
        filter: the S5 rules. Its reachability is "none": the scenes are planned without the
            arm (the evaluation scores the hypotheses that pass the cheap rules, so training
            sees that distribution; IK would cost 7-20 ms per hypothesis and does not change a
            grasp's geometry).
        gpis: the GPIS settings.
        closing: how the kinematic hand closes for the ground-truth labels
            (`fingers_stop_at_table: true` stops the fingers at the table instead of sliding
            them along it, `vhgrasp.robot.hand`); recorded as the manifest's `labels.closing`.
    """

    xy_jitter: float = 0.03
    mesh_resolution: int = counted(48, 8, 256)
    max_samples_per_scene: int = counted(200, 1, 100_000)
    surface_planner: SurfacePlannerConfig = SurfacePlannerConfig()
    filter: FilterConfig = FilterConfig(reachability="none")
    gpis: GpisConfig = field(default_factory=GpisConfig)
    closing: ClosingConfig = ClosingConfig()

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.filter.reachability != "none":
            raise ConfigError(f"'generation.scene.filter.reachability' must be \"none\" (the training scenes are "
                              f"planned without the arm), got {self.filter.reachability!r}; leave it out")
        if not (math.isfinite(self.xy_jitter) and self.xy_jitter >= 0):
            raise ConfigError(f"'generation.scene.xy_jitter' must be a distance >= 0 (m), got {self.xy_jitter!r}; "
                              "give one")

    def to_dict(self) -> dict:
        """These settings plus the planner and label settings they imply (for the manifest)."""
        settings = dataclasses.asdict(self)
        del settings["closing"]  # a label setting: under labels
        return dict(settings,
                    planners={"surface": dataclasses.asdict(self.surface_planner),
                              "skeleton": dataclasses.asdict(SkeletonPlannerConfig())},
                    labels={"uncertainty": dataclasses.asdict(PoseUncertainty()), "frame": "object resting frame O",
                            "success_threshold": 0.8, "closing": dataclasses.asdict(self.closing)},
                    touch_contacts="middle fingertip ray against the true mesh (apps.reconstruct.observe)")


@dataclass(frozen=True)
class GenerationSettings:
    """The `generation:` section of a scenario: what `vhgrasp generate` makes (its options go
    over these).

    Args:
        seed: the plan's base seed (each scene's seed and touch count, the object variants:
            `vhgrasp.learning.dataset.plan_scenes`); the scenario's `random_seed` unless set.
        touches: [low, high]: each scene's touch count, uniform in low..high (the paper: 1..5).
        scenes_per_variant: consecutive scenes sharing one object variant (mesh, scale,
            stable pose) at other spots, yaws and touches.
        scene: how each scene is made.
    """

    seed: int = counted(0, *SEED_RANGE)
    touches: tuple[int, int] = counted(TOUCHES_RANGE, 0, MAX_CONTACTS)
    scenes_per_variant: int = counted(4, 1, MAX_SCENES)
    scene: SceneConfig = SceneConfig()

    def __post_init__(self) -> None:
        object.__setattr__(self, "touches", tuple(self.touches))
        check_ranges(self)
        low, high = self.touches
        if low > high:
            raise ConfigError(f"'generation.touches' {list(self.touches)} is not a range low..high; give "
                              "[low, high] with low <= high")
