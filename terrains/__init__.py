"""What the world is: the obstacle course (sub-terrain generators, lanes, curriculum, Newton hook).

``generate_terrain(TerrainConfig())`` builds the course; :mod:`terrains.newton_terrain` adds it
to a Newton builder; :mod:`terrains.curriculum` (torch) moves envs between lanes.
"""

from terrains.config import TERRAIN_PRESETS, TERRAIN_TYPES, TerrainConfig, level_difficulty
from terrains.terrain import Terrain, generate_terrain

__all__ = ["TERRAIN_PRESETS", "TERRAIN_TYPES", "Terrain", "TerrainConfig", "generate_terrain", "level_difficulty"]
