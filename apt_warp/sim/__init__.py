"""Newton simulation layer: N replicated HOUND worlds stepped by SolverMuJoCo (MuJoCo-Warp)."""

from apt_warp.sim.config import SimConfig
from apt_warp.sim.quadruped import QuadrupedSim

__all__ = ["QuadrupedSim", "SimConfig"]
