"""The epochs of AptPPO's update as mini-batch steps on static buffers, run eagerly or replayed as CUDA
graphs: :class:`PPOMiniBatchStep` (the sync-free PPO epochs) and :class:`EstimatorMiniBatchStep` (the
concurrent estimator's epochs, eager in every loop, graphed with the PPO step).

A teacher update dispatches about 12,100 kernels (``experiments/update_ops.py``: 393 per PPO
mini-batch, 91 per estimator mini-batch; the APT terms' batch means come from
:meth:`~apt_warp.rl.distribution.AptGaussianDistribution.term_means`, a dozen kernels where the per-sample
terms took a hundred), so on a GPU it is bound by the host's dispatch, not by the arithmetic. With ``graphed=True`` the first update captures one mini-batch step of each (gather,
forward, losses, backward, gradient clipping, Adam, for PPO the adaptive learning rate, and the loss
sums) and every mini-batch after that is one graph replay. The rollout is copied into buffers of its
own at every update (rsl-rl reassigns ``storage.advantages``), the mini-batch indices go through one
static index tensor, and the normalisers' ``_std`` (which rsl-rl reassigns on every update) is copied
back into the tensor the graphs read. Eager and graphed steps are the same code; the eager ones are
pinned to rsl-rl's loop and the graphed ones, their capture emulated on the CPU, too, in
``tests/test_rl_ppo.py``.
"""

from __future__ import annotations

import torch
import torch.nn as nn
from rsl_rl.modules import EmpiricalNormalization
from rsl_rl.utils import reduce_gradients_in_buckets
from tensordict import TensorDict

from apt_warp.rl.distribution import TERM_NAMES

WARMUP_STEPS = 3  # eager steps on a side stream before a capture (cuBLAS and autograd set-up)


def require_cuda(alg, flag: str) -> None:
    if not str(alg.device).startswith("cuda"):
        raise ValueError(f"{flag} needs a CUDA device (CUDA graphs), got {alg.device!r}")


def capture_graph(body, warm_up, what: str, flag: str, mode: str = "global") -> torch.cuda.CUDAGraph:
    """``warm_up()`` on a side stream, then ``body()`` captured (recorded, not run) as a CUDA graph;
    ``mode``: torch.cuda.graph's ``capture_error_mode`` (``TeacherConfig.graph_capture_mode``)."""
    stream = torch.cuda.Stream()
    stream.wait_stream(torch.cuda.current_stream())
    with torch.cuda.stream(stream):
        warm_up()
    torch.cuda.current_stream().wait_stream(stream)
    graph = torch.cuda.CUDAGraph()
    try:
        with torch.cuda.graph(graph, capture_error_mode=mode):
            body()
    except Exception as e:  # nothing ran; a half capture is not used
        raise RuntimeError(f"{flag}: capturing {what} as a CUDA graph failed ({e}); "
                           f"train without --set teacher.{flag}=true") from e
    return graph


class CapturedStep:
    """One mini-batch step that reads and writes only tensors that live as long as it does, so that it
    can be captured as a CUDA graph once and replayed. Subclasses give ``_step`` and ``_state``."""

    def __init__(self, alg, graphed: bool) -> None:
        if graphed:
            require_cuda(alg, "graphed_update")
        self.alg, self.graphed = alg, graphed
        self.graph: torch.cuda.CUDAGraph | None = None
        self.idx: torch.Tensor | None = None  # the mini-batch's sample indices

    @property
    def optimizer(self) -> torch.optim.Optimizer:
        raise NotImplementedError

    def _step(self, zero_grad: bool) -> None:
        raise NotImplementedError

    def _sums(self) -> list[torch.Tensor]:
        """The tensors besides parameters and optimiser state that a step changes (sums, learning rate)."""
        raise NotImplementedError

    def _state(self) -> list[torch.Tensor]:
        """Every tensor a step changes in place: parameters, optimiser state and accumulators."""
        params = [p for g in self.optimizer.param_groups for p in g["params"]]
        state = [t for p in params for t in self.optimizer.state.get(p, {}).values() if torch.is_tensor(t)]
        return [p.data for p in params] + state + self._sums()

    def step(self) -> None:
        """The mini-batch at ``self.idx``: a replay once captured, else the eager step."""
        if self.graphed and self.graph is None:
            self._capture()
        if self.graph is not None:
            self.graph.replay()
        else:
            self._step(zero_grad=True)

    def warm_up(self, steps: int = WARMUP_STEPS) -> None:
        """Eager steps that leave every tensor as it was (what a capture needs run once beforehand)."""
        params = [p for g in self.optimizer.param_groups for p in g["params"]]
        fresh = [p for p in params if not self.optimizer.state.get(p)]
        saved = [(t, t.clone()) for t in self._state()]
        cuda = str(self.alg.device).startswith("cuda")
        rng = torch.get_rng_state(), torch.cuda.get_rng_state(self.alg.device) if cuda else None
        for _ in range(steps):
            self._step(zero_grad=True)
        torch.set_rng_state(rng[0])  # the PPO step samples actions; the update's permutations stay the same
        if cuda:
            torch.cuda.set_rng_state(rng[1], self.alg.device)
        with torch.no_grad():
            for t, s in saved:
                t.copy_(s)
            for p in fresh:  # state the optimiser made in the warm-up: a fresh start (zero moments, step 0)
                for t in self.optimizer.state[p].values():
                    if torch.is_tensor(t):
                        t.zero_()
        self.optimizer.zero_grad(set_to_none=True)

    def _capture(self) -> None:
        # backward in the capture writes the gradients the graph owns
        self.graph = capture_graph(lambda: self._step(zero_grad=False), self.warm_up, type(self).__name__,
                                   "graphed_update", self.alg.graph_capture_mode)


def pin_normalisers(alg, pinned: dict[int, torch.Tensor]) -> None:
    """rsl-rl's ``EmpiricalNormalization.update`` assigns a new ``_std``; give each normaliser back the
    first one (``pinned``: normaliser id -> that tensor), with the new values."""
    for m in (*alg.actor.modules(), *alg.critic.modules()):
        if isinstance(m, EmpiricalNormalization):
            first = pinned.setdefault(id(m), m._std)
            if m._std is not first:
                first.copy_(m._std)
                m._std = first


class PPOMiniBatchStep(CapturedStep):
    """The PPO epochs of one update for :class:`apt_warp.rl.ppo.AptPPO` (feed-forward models, one GPU)."""

    def __init__(self, alg, graphed: bool = False) -> None:
        super().__init__(alg, graphed)
        dev = alg.device
        self.lr = torch.tensor(float(alg.learning_rate), device=dev)
        self.sums = torch.zeros(3, device=dev)  # value, surrogate, objective
        self.term_sums = torch.zeros(len(TERM_NAMES), device=dev)
        self.kl = torch.zeros(2, device=dev)  # sum over the mini-batches, the last one
        self.buffers: dict[str, torch.Tensor] | None = None
        self.obs_buffers: dict[str, torch.Tensor] | None = None
        self._std: dict[int, torch.Tensor] = {}  # normaliser -> the _std tensor the graphs read

    def run(self) -> dict[str, float]:
        """Run the PPO epochs on ``alg.storage``; returns the mean losses and APT terms, updates
        ``alg.learning_rate``. One host sync."""
        alg = self.alg
        steps = alg.num_learning_epochs * alg.num_mini_batches
        self._load()
        pin_normalisers(alg, self._std)
        for group in self.optimizer.param_groups:
            group["lr"] = self.lr  # the fused step reads the tensor, so a change in a step applies to that step
        self.lr.fill_(float(alg.learning_rate))
        for t in (self.sums, self.term_sums, self.kl):
            t.zero_()
        mb = self.idx.shape[0]
        # rsl-rl's mini_batch_generator: one permutation for all epochs
        indices = torch.randperm(alg.num_mini_batches * mb, device=alg.device)
        for _ in range(alg.num_learning_epochs):
            for i in range(alg.num_mini_batches):
                self.idx.copy_(indices[i * mb : (i + 1) * mb])
                self.step()
        obs = alg.storage.observations.flatten(0, 1)
        alg.actor.update_normalization(obs)
        alg.critic.update_normalization(obs)
        pin_normalisers(alg, self._std)  # the estimator's epochs read the estimator normaliser next
        adaptive = self._adaptive()
        out = torch.cat([self.sums / steps, self.term_sums / steps, self.kl[:1] / steps, self.kl[1:], self.lr.view(1)])
        vals = out.tolist()  # the one host sync
        alg.learning_rate = vals[-1]
        for group in self.optimizer.param_groups:
            group["lr"] = alg.learning_rate  # a float again: checkpoints keep rsl-rl's format
        alg.storage.clear()
        result = {"value": vals[0], "surrogate": vals[1], "entropy": vals[2]}
        result.update(zip(TERM_NAMES, vals[3 : 3 + len(TERM_NAMES)]))
        if adaptive:
            result.update(policy_kl=vals[3 + len(TERM_NAMES)], policy_kl_last=vals[4 + len(TERM_NAMES)])
        return result

    @property
    def optimizer(self) -> torch.optim.Optimizer:
        return self.alg.optimizer

    def _adaptive(self) -> bool:
        return self.alg.desired_kl is not None and self.alg.schedule == "adaptive"

    def _sums(self) -> list[torch.Tensor]:
        return [self.lr, self.sums, self.term_sums, self.kl]

    def _step(self, zero_grad: bool) -> None:
        """One mini-batch at ``self.idx``: in place on the parameters, optimiser state, lr and sums only."""
        alg, idx = self.alg, self.idx
        b = {k: v[idx] for k, v in self.buffers.items()}
        obs = TensorDict({k: v[idx] for k, v in self.obs_buffers.items()}, batch_size=[idx.shape[0]])
        alg.actor(obs, stochastic_output=True)
        log_prob = alg.actor.get_output_log_prob(b["actions"])
        values = alg.critic(obs)
        params = alg.actor.output_distribution_params
        dist = alg.distribution
        term_means = dist.term_means()
        objective_mean = dist.objective_weights() @ term_means
        lr = self.lr
        if self._adaptive():
            with torch.no_grad():
                kl = alg.actor.get_kl_divergence((b["old_mu"], b["old_sigma"]), params).mean()
                lower = torch.clamp(lr / 1.5, min=1e-5)
                higher = torch.clamp(lr * 1.5, max=1e-2)
                lr.copy_(torch.where(kl > 2.0 * alg.desired_kl, lower,
                                     torch.where((kl < alg.desired_kl / 2.0) & (kl > 0.0), higher, lr)))
                self.kl[0].add_(kl)
                self.kl[1].copy_(kl)
        ratio = torch.exp(log_prob - torch.squeeze(b["old_log_prob"]))
        advantages = torch.squeeze(b["advantages"])
        clipped_ratio = torch.clamp(ratio, 1.0 - alg.clip_param, 1.0 + alg.clip_param)
        surrogate_loss = torch.max(-advantages * ratio, -advantages * clipped_ratio).mean()
        if alg.use_clipped_value_loss:
            clipped = b["values"] + (values - b["values"]).clamp(-alg.clip_param, alg.clip_param)
            value_loss = torch.max((values - b["returns"]).pow(2), (clipped - b["returns"]).pow(2)).mean()
        else:
            value_loss = (b["returns"] - values).pow(2).mean()
        loss = surrogate_loss + alg.value_loss_coef * value_loss - alg.entropy_coef * objective_mean
        if zero_grad:
            self.optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(alg.actor.parameters(), alg.max_grad_norm)
        nn.utils.clip_grad_norm_(alg.critic.parameters(), alg.max_grad_norm)
        self.optimizer.step()
        with torch.no_grad():
            self.sums.add_(torch.stack([value_loss, surrogate_loss, objective_mean]))
            self.term_sums.add_(term_means)

    def _load(self) -> None:
        """Point the step at the rollout: eagerly the storage's own tensors; for a graph, copies in buffers
        of its own (allocated on the first update), since rsl-rl reassigns ``storage.advantages``."""
        alg, st = self.alg, self.alg.storage
        mu, sigma = (p.flatten(0, 1) for p in st.distribution_params)
        src = {"actions": st.actions.flatten(0, 1), "values": st.values.flatten(0, 1),
               "returns": st.returns.flatten(0, 1), "old_log_prob": st.actions_log_prob.flatten(0, 1),
               "advantages": st.advantages.flatten(0, 1), "old_mu": mu, "old_sigma": sigma}
        obs = st.observations.flatten(0, 1)
        obs_src = {k: obs[k] for k in sorted(set(alg.actor.obs_groups) | set(alg.critic.obs_groups))}
        if self.idx is None:
            n = src["actions"].shape[0]
            self.idx = torch.zeros(n // alg.num_mini_batches, dtype=torch.long, device=alg.device)
        if not self.graphed:
            self.buffers, self.obs_buffers = src, obs_src
            return
        if self.buffers is None:
            self.buffers = {k: torch.empty_like(v) for k, v in src.items()}
            self.obs_buffers = {k: torch.empty_like(v) for k, v in obs_src.items()}
        for k, v in src.items():
            self.buffers[k].copy_(v)
        for k, v in obs_src.items():
            self.obs_buffers[k].copy_(v)


class EstimatorMiniBatchStep(CapturedStep):
    """The estimator's supervised epochs on the last rollout (``storage.observations``: the "policy" and
    "estimator_target" groups), with the same number of epochs and mini-batches as PPO."""

    def __init__(self, alg, graphed: bool = False) -> None:
        super().__init__(alg, graphed)
        self.policy: torch.Tensor | None = None
        self.target: torch.Tensor | None = None
        self.names: list[str] | None = None  # estimator_loss's parts, in its order
        self.sums: torch.Tensor | None = None

    def run(self) -> dict[str, float]:
        """Returns the mean of every loss part; one host sync."""
        alg = self.alg
        actor = alg._raw_actor
        obs = alg.storage.observations.flatten(0, 1)
        policy, target = obs[actor.policy_group], obs[actor.estimator_target_group]
        n = policy.shape[0]
        size = n // alg.num_mini_batches
        if size == 0:
            raise ValueError(f"{n} samples cannot make {alg.num_mini_batches} mini-batches")
        if self.idx is None:
            self.idx = torch.zeros(size, dtype=torch.long, device=policy.device)
            with torch.no_grad():
                self.names = list(actor.estimator_loss(policy[:1], target[:1]))
            self.sums = torch.zeros(len(self.names), device=policy.device)
        if not self.graphed:  # eagerly the storage's tensors; a graph reads copies of its own
            self.policy, self.target = policy, target
        elif self.policy is None:
            self.policy, self.target = policy.clone(), target.clone()
        else:
            self.policy.copy_(policy)
            self.target.copy_(target)
        self.sums.zero_()
        for _ in range(alg.num_learning_epochs):
            perm = torch.randperm(n, device=policy.device)
            for i in range(alg.num_mini_batches):
                self.idx.copy_(perm[i * size : (i + 1) * size])
                self.step()
        # Leave no gradient behind: PPO clips the norm over all actor parameters, and a stale estimator
        # gradient would change its step (and make resumed runs differ).
        self.optimizer.zero_grad(set_to_none=True)
        steps = alg.num_learning_epochs * alg.num_mini_batches
        return dict(zip(self.names, (self.sums / steps).tolist()))  # the one host sync

    @property
    def optimizer(self) -> torch.optim.Optimizer:
        return self.alg.estimator_optimizer

    def _sums(self) -> list[torch.Tensor]:
        return [self.sums]

    def _step(self, zero_grad: bool) -> None:
        alg = self.alg
        actor = alg._raw_actor
        parts = actor.estimator_loss(self.policy[self.idx], self.target[self.idx])
        if zero_grad:
            self.optimizer.zero_grad()
        parts["estimator"].backward()
        if alg.is_multi_gpu:  # average over ranks, as PPO does for the policy (untested: no multi-GPU here)
            reduce_gradients_in_buckets(actor.estimator_parameters(), alg.gpu_world_size, alg.grad_reduce_bucket_mb)
        if alg.estimator_max_grad_norm is not None:
            nn.utils.clip_grad_norm_(actor.estimator_parameters(), alg.estimator_max_grad_norm)
        self.optimizer.step()
        with torch.no_grad():
            self.sums.add_(torch.stack([parts[k] for k in self.names]))
