"""Ground for the robots: a flat plane, or the paper's rough heightfield.

Rough terrain (Section 4.1): "random surface irregularities, where the height
follows a uniform distribution between 0.005 and 0.025, and the minimum height
variation is 0.005 (in m)". Each cell of a heightfield grid gets a height drawn
uniformly from {0.005, 0.010, ..., 0.025} m (the range quantised at the 0.005 m
step), seeded. The grid spacing is IsaacLab's horizontal scale of 0.1 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from tkoop.errors import TkoopConfigError

TERRAINS = ("flat", "rough")


@dataclass(frozen=True)
class RoughTerrainConfig:
    """Heightfield parameters (units: m)."""

    height_min: float = 0.005
    height_max: float = 0.025
    height_step: float = 0.005  # minimum height variation
    cell_size: float = 0.1  # horizontal scale (IsaacLab)
    half_extent: float = 30.0  # the field covers [-30, 30]^2 m
    spawn_half_extent: float = 8.0  # robots spawn in [-8, 8]^2 m: a 20 s PPO episode at
    # 1 m/s (<= 20 m) never leaves the field (beyond it there is no ground)

    def __post_init__(self) -> None:
        if not 0.0 <= self.spawn_half_extent < self.half_extent:
            raise TkoopConfigError(f"spawn_half_extent {self.spawn_half_extent} must lie in "
                                   f"[0, half_extent = {self.half_extent})")

    def heights(self, seed: int) -> np.ndarray:
        """(rows, cols) cell heights [m], quantised to ``height_step``."""
        n = int(round(2 * self.half_extent / self.cell_size)) + 1
        levels = np.arange(self.height_min, self.height_max + 0.5 * self.height_step,
                           self.height_step)
        rng = np.random.default_rng(seed)
        return levels[rng.integers(0, len(levels), size=(n, n))]


def add_ground(spec: mujoco.MjSpec, terrain: str, seed: int = 0,
               rough: RoughTerrainConfig | None = None) -> float:
    """Adds the ground to ``spec``; returns the half extent [m] robots may spawn in.

    Flat: an infinite plane at z = 0. Rough: a heightfield whose surface lies
    between 0.005 and 0.025 m.
    """
    if terrain not in TERRAINS:
        raise TkoopConfigError(f"unknown terrain {terrain!r}; choose one of {TERRAINS}")
    spec.worldbody.add_light(pos=[0, 0, 3], dir=[0, 0, -1])
    # a checker of 0.5 m squares, so rendered clips show motion (visual only: no physics)
    spec.add_texture(name="ground", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=64, height=64,
                     rgb1=[0.42, 0.45, 0.48], rgb2=[0.30, 0.33, 0.36])
    material = spec.add_material(name="ground", texrepeat=[2.0, 2.0], texuniform=True)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "ground"
    if terrain == "flat":
        spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE,
                                size=[0, 0, 0.05], friction=[1.0, 0.005, 0.0001],
                                material="ground")
        return 0.0
    rough = rough or RoughTerrainConfig()
    heights = rough.heights(seed)
    low, span = heights.min(), heights.max() - heights.min()
    hfield = spec.add_hfield(name="terrain", nrow=heights.shape[0], ncol=heights.shape[1],
                             size=[rough.half_extent, rough.half_extent, span, 0.1])
    # MuJoCo rescales elevation data to [0, 1] and multiplies by size[2]; with the geom at
    # z = min(h), the surface lies at z = h exactly.
    hfield.userdata = ((heights - low) / span).ravel().tolist()
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="terrain",
                            pos=[0.0, 0.0, low], friction=[1.0, 0.005, 0.0001],
                            material="ground")
    return rough.spawn_half_extent
