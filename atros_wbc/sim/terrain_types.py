"""Terrain types and their ground contact: the type names of the training grid's tiles
(:data:`TERRAIN_TYPES`, which of them are boxes, which have risers) and the contact parameters of
each (:class:`ContactProfile`: friction range, contact stiffness, tyre rolling resistance).
"""

from __future__ import annotations

from dataclasses import dataclass

from atros_wbc.robot.constants import GRAVITY, WHEEL_RADIUS

TERRAIN_TYPES: tuple[str, ...] = (
    "flat",
    "grass",
    "stairs_up",
    "stairs_down",
    "slope_up",
    "slope_down",
    "rough",
    "curbs",
)
"""Sub-terrain types. Up/down is seen from the robot leaving the tile centre: ``stairs_up`` and
``slope_up`` have the centre in a pit and climb outward, ``*_down`` have a raised centre and
descend outward. ``rough`` is discrete rectangular obstacles on small roughness; ``curbs`` are
single steps up and down of random height, wide terraces apart. Flat tiles, stairs and curbs
are boxes (:data:`BOX_TERRAINS`: vertical risers, flat treads), the others height fields."""

BOX_TERRAINS: tuple[str, ...] = ("flat", "stairs_up", "stairs_down", "curbs")
"""The terrain types built from box geoms (on the grid; ``terrain="flat"`` is a plane)."""


STEP_TERRAINS: tuple[str, ...] = ("stairs_up", "stairs_down", "curbs")
"""The terrain types with vertical risers (``CommandConfig.stair_speed`` applies on them)."""


def terrain_type_index(name: str) -> int:
    """Index of terrain type ``name`` in :data:`TERRAIN_TYPES` (``ValueError`` if unknown)."""
    try:
        return TERRAIN_TYPES.index(name)
    except ValueError:
        valid = ", ".join(TERRAIN_TYPES)
        raise ValueError(f"unknown terrain type {name!r}; valid types: {valid}") from None


@dataclass(frozen=True)
class ContactProfile:
    """Ground contact parameters of one terrain type.

    * ``friction``: ``(low, high)`` range of the sliding (Coulomb) friction coefficient μ
      (dimensionless); every environment draws its μ uniformly from it (domain randomisation).
    * ``solref``: MuJoCo ``solref = (timeconst [s], dampratio [-])`` of the ground contacts. The
      contact behaves like a mass-spring-damper with that time constant: a larger time constant
      is a softer ground (deeper penetration, slower push-back); ``dampratio = 1`` is critically
      damped. MuJoCo needs ``timeconst >= 2 * timestep``.
    * ``rolling_resistance``: tyre rolling-resistance coefficient c_rr (dimensionless): a wheel
      pressed on the ground with normal force N [N] is resisted by F = c_rr * N [N] while rolling.
      :meth:`rolling_friction` converts it to MuJoCo's rolling friction coefficient [m].
    """

    friction: tuple[float, float]
    solref: tuple[float, float]
    rolling_resistance: float

    def __post_init__(self) -> None:
        lo, hi = self.friction
        if not 0.0 < lo <= hi:
            raise ValueError(f"friction must be a range 0 < low <= high, got {self.friction}")
        if not (self.solref[0] > 0.0 and self.solref[1] > 0.0):
            raise ValueError(f"solref (timeconst, dampratio) must be positive, got {self.solref}")
        if not self.rolling_resistance >= 0.0:
            raise ValueError(f"rolling_resistance must be >= 0, got {self.rolling_resistance}")

    def rolling_friction(self, wheel_radius: float = WHEEL_RADIUS) -> float:
        """MuJoCo rolling friction coefficient [m] for a wheel of ``wheel_radius`` [m].

        MuJoCo limits the rolling torque to ``mu_roll * N``; the rolling-resistance force
        ``c_rr * N`` acting at the contact has the moment ``c_rr * N * r`` about the wheel axle,
        so ``mu_roll = c_rr * r``.
        """
        return self.rolling_resistance * wheel_radius

    def wheel_friction_loss(self, robot_mass: float, wheel_radius: float = WHEEL_RADIUS) -> float:
        """Wheel-joint friction loss [N m] equal to the tyre's rolling resistance at the
        nominal wheel load (``robot_mass`` [kg] shared by four wheels)."""
        return self.rolling_friction(wheel_radius) * robot_mass * GRAVITY / 4


HARD_GROUND = ContactProfile(friction=(0.6, 1.0), solref=(0.02, 1.0), rolling_resistance=0.015)
"""Hard ground (concrete, asphalt, stairs, blocks): MuJoCo's default stiff contact (0.02 s,
critically damped) and c_rr = 0.015, the upper end of the 0.010-0.015 usually quoted for
pneumatic tyres on concrete or asphalt (e.g. The Engineering ToolBox, "Rolling Resistance")."""

GRASS_GROUND = ContactProfile(friction=(0.4, 1.1), solref=(0.05, 1.0), rolling_resistance=0.08)
"""Grass/turf: softer contact (time constant 0.05 s, 2.5x the hard ground's), a wider friction
range (wet to dry grass) and c_rr = 0.08, about 5x pavement. Published tyre tables give
c_rr = 0.04-0.08 on medium-hard soil or loose gravel against 0.010-0.015 on concrete (e.g. The
Engineering ToolBox, "Rolling Resistance"; Wong, "Theory of Ground Vehicles"); a small hard
0.086 m wheel sinking into turf sits at the upper end, hence 0.08."""

CONTACT_PROFILES: dict[str, ContactProfile] = {
    name: (GRASS_GROUND if name == "grass" else HARD_GROUND) for name in TERRAIN_TYPES
}
"""Contact profile of every terrain type: grass is soft, everything else is hard ground."""
