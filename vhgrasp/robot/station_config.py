"""The station's configuration: what `systems.station.build_station` builds, as data.

Here, under vhgrasp/, so that both floors read one schema: `systems/` builds the station
from it, and the algorithms and applications of vhgrasp/ (the evaluation's observations,
the scenario) make and pass it without importing `systems`.

The plant and the head camera hold Drake's own configuration structs,
`pydrake.multibody.plant.MultibodyPlantConfig` (`StationConfig.plant`) and
`pydrake.systems.sensors.CameraConfig` (`HeadCameraConfig.sensor`), which YAML files set
with Drake's field names (`plant: {time_step: 0.001}`, `camera: {sensor: {width: 320}}`).
Those structs compare by identity, do not pickle and are mutable; the dataclasses that hold
them compare and hash them by value (`_ByValue`), they are pickled by their YAML (so
evaluation workers can receive a station), and they are to be treated as read-only: change
one with `dataclasses.replace(config, plant=MultibodyPlantConfig(...))`.
"""

from __future__ import annotations

import copyreg
import dataclasses
from dataclasses import dataclass, field

from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.sensors import CameraConfig

from vhgrasp.robot.armar6 import FINGERS
from vhgrasp.config import SEED_RANGE, ConfigError, check_ranges, counted, positive
from vhgrasp.messages import abbreviate
from vhgrasp.perception.depth_noise import DepthNoiseConfig
from vhgrasp.grasping.friction import FrictionConfig
from vhgrasp.scene.objects import DEFAULT_OBJECT, ORIENTATIONS, GraspObject, ObjectLibrary, RandomizationConfig
from vhgrasp.robot.kinematics import RobotPlacement

CONTACT_MODELS = ("point", "hydroelastic", "hydroelastic_with_fallback")
CONTACT_APPROXIMATIONS = ("sap", "lagged", "similar", "tamsi")
CONTACT_SURFACES = ("polygon", "triangle")
MAX_TIME_STEP = 0.01  # s

_DRAKE_STRUCTS = (MultibodyPlantConfig, CameraConfig)


def _drake_struct(cls: type, text: str):
    """A Drake config struct from its `yaml_dump_typed` text (exact: every field from the text)."""
    return yaml_load_typed(schema=cls, data=text, allow_schema_with_no_yaml=False)


for _cls in _DRAKE_STRUCTS:
    copyreg.pickle(_cls, lambda value, cls=_cls: (_drake_struct, (cls, yaml_dump_typed(value))))


def _value_key(value):
    return (type(value).__name__, yaml_dump_typed(value)) if isinstance(value, _DRAKE_STRUCTS) else value


class _ByValue:
    """Equality and hash of a frozen dataclass (declared with eq=False) by the values of its
    fields, Drake's config structs by their YAML."""

    def _key(self) -> tuple:
        return tuple(_value_key(getattr(self, f.name)) for f in dataclasses.fields(self))

    def __eq__(self, other):
        return self._key() == other._key() if type(other) is type(self) else NotImplemented

    def __hash__(self) -> int:
        return hash(self._key())


@dataclass(frozen=True)
class TableConfig:
    """A fixed table; its top is the world's z = 0.

    Args:
        size: x, y, z extents (m).
        centre_xy: the top's centre in the world (m).
        hydroelastic_modulus: compliant-hydroelastic modulus of the top (Pa).
        resolution_hint: the hydroelastic mesh's resolution (m).

    Its friction is StationConfig.friction's (`object_table`, `pad_table`): one table for the
    plant and the ground truth.
    """

    size: tuple[float, float, float] = (0.8, 1.2, 0.05)
    centre_xy: tuple[float, float] = (0.85, -0.15)
    hydroelastic_modulus: float = 1.0e7
    resolution_hint: float = 0.05

    def __post_init__(self) -> None:
        for i, extent in enumerate(self.size):
            positive(extent, f"table.size[{i}]", "m")
        positive(self.hydroelastic_modulus, "table.hydroelastic_modulus", "Pa")
        positive(self.resolution_hint, "table.resolution_hint", "m")


def head_camera_sensor() -> CameraConfig:
    """The head camera's image, intrinsics and ranges: 640 x 480, 58 degrees horizontal field
    of view (square pixels, centred principal point), clipping 0.05-6 m, valid depth
    0.35-3.5 m, rendered by VTK."""
    return CameraConfig(width=640, height=480, focal=CameraConfig.FovDegrees(x=58.0), clipping_near=0.05,
                        clipping_far=6.0, z_near=0.35, z_far=3.5, renderer_name="vtk")


# CameraConfig fields that describe what `ApplyCameraConfig` adds around a camera (where it is
# mounted, its frame rate and delays, which images it publishes over LCM). The head camera
# is welded to the head's DepthCamera body, renders whenever its outputs are evaluated and
# always has its colour, depth and label images: these must keep Drake's defaults.
NOT_APPLICABLE_SENSOR_FIELDS = ("X_PB", "name", "fps", "capture_offset", "output_delay", "rgb", "depth", "label",
                                "do_compress", "lcm_bus")


@dataclass(frozen=True, eq=False)
class HeadCameraConfig(_ByValue):
    """The PrimeSense-class RGB-D camera in ARMAR-6's head.

    Args:
        sensor: Drake's CameraConfig of its images: width, height, focal (in YAML
            `focal: !FovDegrees {x: 58}` or `!FocalLength {x: 577}`; without a tag Drake reads
            a FocalLength), center_x/y, clipping_near/far, z_near/z_far (the valid depth:
            outside it the depth image holds no return), X_BC/X_BD, renderer_name,
            renderer_class ("" or "RenderEngineVtk"), background, show_rgb. Its other fields
            (NOT_APPLICABLE_SENSOR_FIELDS) must keep Drake's defaults.
        look_at: world point the head turns to centre (neck yaw and pitch are solved
            for it within their limits); None keeps RobotPlacement's neck angles.
        depth_noise: the structured-light sensor's depth noise (`vhgrasp.perception.depth_noise`;
            on by default; `enabled: false` is perfect depth, configs/perfect_depth.yaml).
    """

    sensor: CameraConfig = field(default_factory=head_camera_sensor)
    look_at: tuple[float, float, float] | None = (0.66, -0.20, 0.03)
    depth_noise: DepthNoiseConfig = field(default_factory=DepthNoiseConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.sensor, CameraConfig):
            raise ConfigError(f"'camera.sensor' must be a pydrake CameraConfig, got {type(self.sensor).__name__}")
        drake_default = CameraConfig()
        for name in NOT_APPLICABLE_SENSOR_FIELDS:
            value, default = getattr(self.sensor, name), getattr(drake_default, name)
            if hasattr(type(default), "__fields__"):  # a struct (X_PB): compared by its YAML
                value, default = yaml_dump_typed(value), yaml_dump_typed(default)
            if value != default:
                raise ConfigError(f"'camera.sensor.{name}' does not apply to the head camera (welded to the head, "
                                  "rendered at every evaluation, no LCM); leave it out")
        if self.sensor.renderer_class not in ("", "RenderEngineVtk"):
            raise ConfigError(f"'camera.sensor.renderer_class' must be \"\" or \"RenderEngineVtk\" (the station "
                              f"renders with VTK), got {self.sensor.renderer_class!r}")
        try:
            self.sensor.MakeCameras()  # Drake's own checks: sizes, focal, principal point, ranges
        except RuntimeError as error:
            raise ConfigError(f"'camera.sensor': {' '.join(str(error).split())}") from None


@dataclass(frozen=True)
class HandDriverConfig:
    """Tendon transmission of the ARMAR-6 hand (`systems.hand_driver`'s module docstring).

    Args:
        finger_moment_arms: r_j (m) of proximal, middle and distal joints of the four fingers.
        thumb_moment_arms: r_j (m) of the thumb's two joints.
        spring_per_moment_arm: kappa (N/rad); return spring k_j = kappa r_j.
        tendon_stiffness: k_t (N/m).
        tendon_damping: d_t (N s/m).
        max_tension: T_max (N), the motor's force limit.
        closing_time: seconds for a motor to go from open to closed.
        update_period: period of the driver's motor update (s); the station uses the
            plant's time step.
    """

    finger_moment_arms: tuple[float, float, float] = (0.010, 0.008, 0.006)
    thumb_moment_arms: tuple[float, float] = (0.010, 0.006)
    spring_per_moment_arm: float = 25.0
    tendon_stiffness: float = 5000.0
    tendon_damping: float = 20.0
    max_tension: float = 80.0
    closing_time: float = 0.8
    update_period: float = 1e-3
    finger_names: tuple[str, ...] = field(default_factory=lambda: tuple(f.name for f in FINGERS))


def station_plant() -> MultibodyPlantConfig:
    """The station's plant: a 2 ms step, hydroelastic contact with point fallback, SAP."""
    return MultibodyPlantConfig(time_step=2e-3, contact_model="hydroelastic_with_fallback",
                                discrete_contact_approximation="sap")


@dataclass(frozen=True, eq=False)
class StationConfig(_ByValue):
    """Everything that makes one station.

    Args:
        plant: Drake's MultibodyPlantConfig. Its time_step is the plant's step (s; the hand
            driver works at this rate too): 2 ms keeps the closing hand stable with SAP and
            doubles the real-time rate of 1 ms. discrete_contact_approximation "sap" is the
            one under which light boxes and lying cylinders come to rest on the table at
            2 ms (measured after 1 s: box 0.1 mm/s, cob-pringles 0.01 mm/s; "lagged" leaves
            them vibrating at 300 mm/s and 1.4 mm/s).
        robot: where the robot stands and how it holds torso and head.
        table, camera: see their dataclasses.
        friction: the Coulomb coefficients of the pairs pad-object (the ground truth's,
            keep it), object-table and pad-table (`vhgrasp.grasping.friction`: the plant's geometries
            get the coefficients whose Drake combinations are these).
        object_name: an object of the library (procedural names, or names in `objects_dir`).
        objects_dir: a folder with index.csv (the format of shared/objects), or None.
        object_seed: None for the canonical object; an int for a random variant: a stable pose,
            yaw and scale, or, with object_orientation "any", a random rotation and scale.
        object_orientation: "stable" (default): a seeded variant rests on the table, a free
            body. "any": it is turned uniformly at random in 3D, as the paper turns its objects
            (`vhgrasp.scene.objects.RandomizationConfig`), and held where it is (welded to the
            world: it would not rest so), for force-closure evaluations and training data; the
            closed loop, which lifts the object, refuses it.
        object_xy, object_yaw: where the object rests on the table (m, rad).
        object_density: None (default): the object's real mass, `vhgrasp.scene.masses.object_mass`
            (the published mass of a YCB object, configs/object_masses.csv, else a density of its
            category times the mesh's volume; x scale^3 for a scaled variant); a number: a
            uniform density (kg/m^3) instead.
        arm_kp, arm_kd: PD gains of each arm joint (N m/rad, N m s/rad).
        held_kp, held_kd: PD gains that hold torso and neck.
        hand: the tendon transmission.
        meshcat: add a Meshcat visualizer (see build_station's meshcat argument).
    """

    plant: MultibodyPlantConfig = field(default_factory=station_plant)
    robot: RobotPlacement = field(default_factory=RobotPlacement)
    table: TableConfig = field(default_factory=TableConfig)
    camera: HeadCameraConfig = field(default_factory=HeadCameraConfig)
    friction: FrictionConfig = field(default_factory=FrictionConfig)
    object_name: str | None = DEFAULT_OBJECT
    objects_dir: str | None = None
    object_seed: int | None = counted(None, *SEED_RANGE)
    object_xy: tuple[float, float] = (0.66, -0.20)
    object_yaw: float = 0.0
    # Out of the repr, which keys cached observations and runs (`observation_key`): the keys of
    # stations with stable poses do not depend on this field.
    object_orientation: str = field(default="stable", repr=False)
    object_density: float | None = None
    arm_kp: float = 4000.0
    arm_kd: float = 120.0
    held_kp: float = 1.0e5
    held_kd: float = 2.0e3
    hand: HandDriverConfig = field(default_factory=HandDriverConfig)
    meshcat: bool = False

    def __post_init__(self) -> None:
        plant = self.plant
        if not isinstance(plant, MultibodyPlantConfig):
            raise ConfigError(f"'plant' must be a pydrake MultibodyPlantConfig, got {type(plant).__name__}")
        positive(plant.time_step, "plant.time_step", "s")
        if plant.time_step > MAX_TIME_STEP:
            raise ConfigError(f"'plant.time_step' must be at most {MAX_TIME_STEP} s (the hand's contacts are "
                              f"unstable beyond it), got {plant.time_step!r}; lower it")
        for name, allowed in (("contact_model", CONTACT_MODELS),
                              ("discrete_contact_approximation", CONTACT_APPROXIMATIONS),
                              ("contact_surface_representation", CONTACT_SURFACES)):
            if getattr(plant, name) not in allowed:
                raise ConfigError(f"'plant.{name}' must be one of {', '.join(allowed)}, got {getattr(plant, name)!r}; "
                                  "use one of them")
        for name in ("penetration_allowance", "stiction_tolerance", "sap_near_rigid_threshold"):
            positive(getattr(plant, name), f"plant.{name}")
        check_ranges(self)
        if self.object_orientation not in ORIENTATIONS:
            raise ConfigError(f"'object_orientation' must be one of {', '.join(ORIENTATIONS)}, got "
                              f"{abbreviate(self.object_orientation)}; use one of them")
        if self.object_density is not None:
            positive(self.object_density, "object_density", "kg/m^3")
        for name in ("arm_kp", "arm_kd", "held_kp", "held_kd"):
            positive(getattr(self, name), name)
        (cx, cy), (sx, sy, _) = self.table.centre_xy, self.table.size
        x, y = self.object_xy
        if not (abs(x - cx) < sx / 2 and abs(y - cy) < sy / 2):
            raise ConfigError(f"'object_xy' {[x, y]} is off the table top (x {cx - sx / 2:.2f}..{cx + sx / 2:.2f}, "
                              f"y {cy - sy / 2:.2f}..{cy + sy / 2:.2f} m); put the object on the table")

    @property
    def holds_object(self) -> bool:
        """Whether the object is welded where it is put (object_orientation "any")."""
        return self.object_orientation != "stable"

    def observation_key(self) -> str:
        """The station as cached observations and run fingerprints key it: its repr, with the
        object's orientation where it is not the default."""
        text = repr(self)
        return text if not self.holds_object else f"{text} object_orientation={self.object_orientation!r}"

    def object_library(self) -> ObjectLibrary:
        """The `ObjectLibrary` of `objects_dir` that turns seeded variants as this station does."""
        return ObjectLibrary(self.objects_dir, randomization=RandomizationConfig(orientation=self.object_orientation))

    def load_object(self) -> GraspObject | None:
        """The station's object (`object_name` at `object_seed`), or None where it has none."""
        if self.object_name is None:
            return None
        return self.object_library().load(self.object_name, seed=self.object_seed)
