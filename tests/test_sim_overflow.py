"""Solver overflows are counted per world, not printed: a HOUND lying upside down with its trunk
(0.66 m x 0.26 m box) on a 5 cm heightfield touches ~65 cells, more prisms than MuJoCo-Warp's 50
per geom pair, so that world (and only that one) reports the HFIELD overflow bit."""

import mujoco_warp as mjw
import torch

from apt_warp.sim import QuadrupedSim
from apt_warp.sim.config import SimConfig
from terrains import generate_terrain
from terrains.config import TerrainConfig
from terrains.newton_terrain import add_terrain, contact_budget


def test_overflow_is_counted_per_world_and_not_printed(capfd):
    terrain = generate_terrain(TerrainConfig(types=("flat",), levels=(0,), roughness=False, num_sections=1,
                                             border_m=1.0), device="cpu")
    assert terrain.resolution_m <= 0.05  # the premise: the trunk covers more than 50 prisms
    nconmax, njmax = contact_budget()
    sim = QuadrupedSim(SimConfig(num_worlds=2, nconmax=nconmax, njmax=njmax, body_ground_contacts=True,
                                 ground_contacts="mujoco"),
                       terrain_fn=lambda b: add_terrain(b, terrain))
    q, qd = sim.joint_q.clone(), torch.zeros_like(sim.joint_qd)
    q[:, 0:2] = torch.as_tensor(terrain.lane_origins[0][:2], dtype=q.dtype)
    q[1, 2] = 0.065  # trunk half-height 0.07 m: resting on the ground
    q[1, 3:7] = torch.tensor([1.0, 0.0, 0.0, 0.0])  # roll pi (xyzw): legs up
    sim.reset_worlds(torch.ones(2, dtype=torch.bool), q, qd)
    capfd.readouterr()
    for _ in range(3):
        sim.step()
        mask = sim.overflow_mask.tolist()
        assert mask[0] == 0  # standing on its feet: 4 sphere contacts
        assert mask[1] & int(mjw.OverflowType.HFIELD)
    assert "overflow" not in capfd.readouterr().out
