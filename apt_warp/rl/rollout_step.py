"""The policy side of a rollout step (rsl-rl's ``PPO.act`` and ``process_env_step``) on static buffers,
replayed as two CUDA graphs (``teacher.graphed_rollout``).

Per step rsl-rl dispatches about 93 kernels on the policy side (``experiments/update_ops.py``): the actor
and critic, the log-probability, the time-out bootstrap and the storage writes, 0.118 s of a 0.75 s
iteration on an NVIDIA H200. Here the observations, rewards, dones and time-outs are copied into
buffers of this step's own, the storage row is a device index, the normalisers' ``_std`` is pinned as
in :mod:`apt_warp.rl.minibatch_step`, and each half is one replay: 10 launches per step with the
copies. The storage and its Python cursor stay rsl-rl's, so ``compute_returns`` and the update read
what they always read. With ``graphed=False`` the same bodies run eagerly; ``tests/test_rl_ppo.py`` pins
them, and their emulated capture, to rsl-rl's ``act`` and ``process_env_step``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict

from apt_warp.rl.minibatch_step import WARMUP_STEPS, capture_graph, pin_normalisers, require_cuda


class RolloutStep:
    """``act`` / ``process`` for :class:`apt_warp.rl.ppo.AptPPO` (feed-forward models, no RND)."""

    def __init__(self, alg, graphed: bool = False) -> None:
        if graphed:
            require_cuda(alg, "graphed_rollout")
        if alg.rnd or alg.actor.is_recurrent or alg.critic.is_recurrent:
            raise ValueError("the rollout step does not implement RND or recurrent models; turn graphed_rollout off")
        self.alg, self.graphed = alg, graphed
        self.graphs: dict[str, torch.cuda.CUDAGraph] = {}
        self.obs: dict[str, torch.Tensor] | None = None
        self._std: dict[int, torch.Tensor] = {}  # normaliser -> the _std tensor the act graph reads

    # ------------------------------------------------------------------ the two halves
    def act(self, obs: TensorDict) -> torch.Tensor:
        """Actions for ``obs`` (a tensor of this step's: the caller must not keep it across steps); the
        transition goes to the storage's row ``storage.step``."""
        st = self.alg.storage
        if st.step >= st.num_transitions_per_env:
            raise OverflowError("Rollout buffer overflow! You should call clear() before adding new transitions.")
        if self.obs is None:
            self._allocate(obs)
        for k, v in self.obs.items():
            v.copy_(obs[k])
        if st.step == 0:  # an update between rollouts gave the normalisers a new _std
            pin_normalisers(self.alg, self._std)
        self.t.fill_(st.step)
        self._run("act", self._act)
        return self.actions

    def process(self, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> None:
        """The step's rewards (with rsl-rl's time-out bootstrap) and dones into the storage row."""
        self.rewards.copy_(rewards)
        self.dones.copy_(dones)
        if "time_outs" in extras:
            self.time_outs.copy_(extras["time_outs"])
        else:
            self.time_outs.zero_()
        self._run("process", self._process)
        self.alg.storage.step += 1

    def _act(self) -> None:
        alg, st, t = self.alg, self.alg.storage, self.t
        obs = TensorDict(self.obs, batch_size=[self.n])
        actions = alg.actor(obs, stochastic_output=True)
        values = alg.critic(obs)
        log_prob = alg.actor.get_output_log_prob(actions)
        for k, v in self.obs.items():
            st.observations[k].index_copy_(0, t, v.unsqueeze(0))
        st.actions.index_copy_(0, t, actions.unsqueeze(0))
        st.values.index_copy_(0, t, values.unsqueeze(0))
        st.actions_log_prob.index_copy_(0, t, log_prob.view(1, -1, 1))
        for buf, p in zip(st.distribution_params, alg.actor.output_distribution_params):
            buf.index_copy_(0, t, p.unsqueeze(0))
        self.actions.copy_(actions)
        self.values.copy_(values)

    def _process(self) -> None:
        alg, st, t = self.alg, self.alg.storage, self.t
        rewards = self.rewards + alg.gamma * torch.squeeze(self.values * self.time_outs.unsqueeze(1), 1)
        st.rewards.index_copy_(0, t, rewards.view(1, -1, 1))
        st.dones.index_copy_(0, t, self.dones.view(1, -1, 1))

    # ------------------------------------------------------------------ buffers and graphs
    def _allocate(self, obs: TensorDict) -> None:
        alg, st = self.alg, self.alg.storage
        dev = alg.device
        self.n = obs.batch_size[0]
        self.obs = {k: torch.empty_like(v) for k, v in obs.items()}
        self.t = torch.zeros(1, dtype=torch.long, device=dev)
        self.actions = torch.zeros_like(st.actions[0])
        self.values = torch.zeros_like(st.values[0])
        self.rewards = torch.zeros(self.n, device=dev)
        # in the storage's dtypes, converted by the copies outside the graphs
        self.dones = torch.zeros(self.n, dtype=st.dones.dtype, device=dev)
        self.time_outs = torch.zeros(self.n, dtype=st.values.dtype, device=dev)
        if st.distribution_params is None:  # rsl-rl makes them at its first transition
            st.distribution_params = (torch.zeros_like(st.actions), torch.zeros_like(st.actions))

    def _run(self, name: str, body) -> None:
        if not self.graphed:
            body()
            return
        if name not in self.graphs:
            self.graphs[name] = self._capture(body)
        self.graphs[name].replay()

    def _capture(self, body) -> torch.cuda.CUDAGraph:
        """Warm-up calls (they write the same storage row the replay then writes again; the random state
        is put back), then the capture."""
        def warm_up() -> None:
            rng = torch.cuda.get_rng_state(self.alg.device)
            for _ in range(WARMUP_STEPS):
                body()
            torch.cuda.set_rng_state(rng, self.alg.device)

        return capture_graph(body, warm_up, "the rollout step", "graphed_rollout", self.alg.graph_capture_mode)
