"""A sim-to-sim run as a USD stage: :class:`apt_warp.export.rollout_usd.RolloutUsdWriter` (the writer of
``--task export``'s rollouts) fed the MuJoCo robots' link poses. The writer takes its visual shapes and
link order from a Newton model, so one is built from the same hound.xml (its link frames are MuJoCo's
body frames); the stage then reads as an exported Newton rollout does."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from apt_warp.sim2sim.world import MujocoRobots
from robots import MJCF_PATH


class MujocoUsdRecorder:
    """One frame per call of :meth:`add_frame`, the robots where they are in MuJoCo; the course mesh
    with a terrain, a ground quad on the plane."""

    def __init__(self, path: str | Path, robots: MujocoRobots, fps: float) -> None:
        import newton

        from apt_warp.export.rollout_usd import RolloutUsdWriter

        robot = newton.ModelBuilder()
        robot.add_mjcf(str(MJCF_PATH), floating=True, enable_self_collisions=False)
        builder = newton.ModelBuilder()
        builder.replicate(robot, len(robots.datas))
        model = builder.finalize("cpu")
        self.robots = robots
        n = len(robots.datas)
        self.writer = RolloutUsdWriter(path, model, n, fps, terrain=robots.terrain, world_offsets=np.zeros((n, 3)))
        self.body_ids = [robots.model.body(name).id for name in self.writer.link_names]

    def add_frame(self, gait: np.ndarray) -> int:
        """Record the robots' current link poses; ``gait`` [N] (0 trot, 1 bound) colours the trunks."""
        import mujoco

        for d in self.robots.datas:  # after mj_step, xpos/xquat are still those of the tick's start
            mujoco.mj_kinematics(self.robots.model, d)
        poses = [np.concatenate([d.xpos[self.body_ids], d.xquat[self.body_ids][:, [1, 2, 3, 0]]], axis=1)
                 for d in self.robots.datas]  # MuJoCo's wxyz to the writer's xyzw
        return self.writer.add_frame(np.concatenate(poses), gait)

    def close(self) -> Path:
        return self.writer.close()
