"""The env state a checkpoint carries (:meth:`state_dict` / :meth:`load_state_dict`: buffers, the
curriculum, the command sampler, clocks) and ``episode_length_buf``, which rsl-rl rebinds and which
therefore copies in place (the CUDA graphs hold the tensor). A mixin of
:class:`apt_warp.env.env.AptEnv`."""

from __future__ import annotations

import torch


class StateMixin:
    @property
    def episode_length_buf(self) -> torch.Tensor:
        """Policy steps since each env's episode began, [num_envs] int64."""
        return self._episode_length

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        # rsl-rl assigns a new tensor (init_at_random_ep_len); the captured CUDA graphs read this one
        self._episode_length.copy_(value)

    def state_dict(self) -> dict:
        """Everything a resumed run needs to continue the same episodes: robots, buffers, commands,
        episode counters, RNG, curriculum, MuJoCo's solver warm start."""
        tensors = {k: v.clone() for k, v in vars(self.b).items() if isinstance(v, torch.Tensor)}
        return {
            "training_iteration": self.training_iteration,
            "generator": self.gen.get_state(),
            "curriculum": None if self.curriculum is None else self.curriculum.state_dict(),
            "curriculum_max_level": self.curriculum_max_level,
            "joint_q": self.sim.joint_q.clone(),
            "joint_qd": self.sim.joint_qd.clone(),
            "tau_dec": self.sim.tau_dec.clone(),
            "a_aux": self.sim.a_aux.clone(),
            "solver": self.sim.solver_state(),
            "buffers": tensors,
            "commands": self.commands.state_dict(),
            "policy_steps": self._policy_steps,
            "episode_length_buf": self.episode_length_buf.clone(),
            "lidar_scan_clock": self._scan_clock.clone(),
            "obs": {k: v.clone() for k, v in self.obs.items()},
        }

    def load_state_dict(self, state: dict) -> None:
        if (state["curriculum"] is None) != (self.curriculum is None):
            raise ValueError("checkpoint and env disagree on whether a terrain curriculum is used")
        if state["joint_q"].shape != self.sim.joint_q.shape:
            raise ValueError(f"checkpoint env state is for {state['joint_q'].shape[0]} envs, not {self.num_envs}")
        self.set_training_iteration(int(state["training_iteration"]))
        self.gen.set_state(state["generator"])
        if self.curriculum is not None:
            self.curriculum.load_state_dict(state["curriculum"])
        self.set_curriculum_max_level(state["curriculum_max_level"])
        dev = self.device
        everyone = torch.ones(self.num_envs, dtype=torch.bool, device=dev)
        self.sim.reset_worlds(everyone, state["joint_q"].to(dev), state["joint_qd"].to(dev))
        self.sim.tau_dec.copy_(state["tau_dec"])
        self.sim.a_aux.copy_(state["a_aux"])
        self.sim.load_solver_state(state["solver"])
        for k, v in state["buffers"].items():
            buf = getattr(self.b, k)
            if buf.shape != v.shape:  # e.g. the body-clearance columns before the shank points
                raise ValueError(f"env buffer {k}: checkpoint {tuple(v.shape)}, this env {tuple(buf.shape)}; a "
                                 "checkpoint of older code cannot resume exactly: carry the run on with "
                                 "--warm-start from its policy file")
            buf.copy_(v)
        if "gait_mean_count" not in state["buffers"]:  # checkpoints from before the count: every entry
            self.b.gait_mean_count.copy_(torch.where(self.b.fresh, 0.0, float(self.b.psi_hist.shape[1])))
        self.commands.load_state_dict(state["commands"])
        self._policy_steps = int(state.get("policy_steps", 0))
        self.episode_length_buf.copy_(state["episode_length_buf"])
        if "lidar_scan_clock" in state:  # checkpoints from before the 40 Hz LiDAR scanned every step
            self._scan_clock.copy_(state["lidar_scan_clock"])
        for k, v in state["obs"].items():
            self.obs[k].copy_(v)
