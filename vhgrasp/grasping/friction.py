"""The one friction table: what the simulated station and the static ground truth both read.

Two judges decide whether a grasp holds: the ground truth (`vhgrasp.grasping.ground_truth`: the
kinematic hand closed on the true mesh, force closure with soft-finger cones of friction
`hand.HAND_CONTACT_MODEL.mu`) and the simulated lift (Drake's MultibodyPlant: the hand's
pads, the object and the table, each geometry with its own Coulomb coefficient). They judge
the same contacts only if they use the same friction, so both read `FrictionConfig`:

* `pad_object`, the ground truth's mu, is `PAD_OBJECT_FRICTION` (1.0). The training labels
  and the shipped network were made with it: it stays what it was, and the simulation is set
  to agree with it (before this table the plant's pads had 1.0 and its objects 0.8, so the
  plant's pad-object pair had 0.889 while the ground truth had 1.0).
* `object_table` and `pad_table` are the simulation's alone (the ground truth has no table
  friction: its closing fingers slide along the table, `vhgrasp.robot.hand`). 0.8 each: the
  object-table pair the station had before (objects 0.8 on a 0.8 table); pad-table was 0.889.

Drake gives each geometry one coefficient and combines two touching geometries' as
``2 mu1 mu2 / (mu1 + mu2)`` (`CalcContactFrictionFromSurfaceProperties`), so the three pair
coefficients fix the three geometry coefficients: with ``a = 1 / mu``, ``a_pad + a_object =
2 / pad_object`` and so on (`geometry_coefficients`; the defaults give pad 1.0, object 1.0,
table 2/3). `systems.station.build_station` sets those on the hand's collision geometries (palm
and phalanges), the object and the table; `tests/test_station.py` reads the combined
coefficients back from the built plant.

Changing `pad_object` in a station file makes the simulation disagree with the ground truth
(labels, the evaluation's judge, the oracle, S7's estimate check keep 1.0) unless the ground
truth is given the same value (`model=ContactModel(mu=...)`).

No numpy, no pydrake: the kinematic hand and the URDF writer (`vhgrasp.robot.armar6`) import it.
"""

from __future__ import annotations

from dataclasses import dataclass

from vhgrasp.config import ConfigError, positive

__all__ = ["PAD_OBJECT_FRICTION", "FrictionConfig", "GeometryFriction", "combined_friction"]

PAD_OBJECT_FRICTION = 1.0
"""The ground truth's pad-object Coulomb coefficient (`hand.HAND_CONTACT_MODEL.mu`) and the
default of `FrictionConfig.pad_object`: the one constant both judges take it from."""


def combined_friction(mu1: float, mu2: float) -> float:
    """Drake's combination of two geometries' coefficients, 2 mu1 mu2 / (mu1 + mu2)."""
    return 0.0 if mu1 + mu2 == 0 else 2.0 * mu1 * mu2 / (mu1 + mu2)


@dataclass(frozen=True)
class GeometryFriction:
    """One Coulomb coefficient (static = dynamic) per geometry: what the plant registers."""

    pad: float  # every collision geometry of the hand: palm and phalanges
    object: float
    table: float


@dataclass(frozen=True)
class FrictionConfig:
    """The Coulomb coefficients (static = dynamic) of the three contact pairs of the station.

    Args:
        pad_object: hand (pads, palm) against the object; the ground truth's mu. Keep it at
            `PAD_OBJECT_FRICTION` unless the ground truth is changed with it (module docstring).
        object_table: the object resting and sliding on the table.
        pad_table: the fingers against the table.
    """

    pad_object: float = PAD_OBJECT_FRICTION
    object_table: float = 0.8
    pad_table: float = 0.8

    def __post_init__(self) -> None:
        for name in ("pad_object", "object_table", "pad_table"):
            positive(getattr(self, name), f"friction.{name}")
        self.geometry_coefficients()  # refuses pairs no geometry coefficients give

    def geometry_coefficients(self) -> GeometryFriction:
        """The per-geometry coefficients whose Drake combinations are the three pairs."""
        po, ot, pt = 1.0 / self.pad_object, 1.0 / self.object_table, 1.0 / self.pad_table
        inverse = {"pad": po + pt - ot, "object": po + ot - pt, "table": ot + pt - po}
        for geometry, a in inverse.items():
            if not a > 0:
                raise ConfigError(
                    f"'friction': no {geometry} coefficient gives these pairs (pad_object {self.pad_object!r}, "
                    f"object_table {self.object_table!r}, pad_table {self.pad_table!r}; Drake combines two "
                    "geometries' mu as 2 mu1 mu2 / (mu1 + mu2), which needs each 1/mu of a pair below the sum "
                    "of the other two pairs' 1/mu); bring the three closer together")
        return GeometryFriction(**{geometry: 1.0 / a for geometry, a in inverse.items()})
