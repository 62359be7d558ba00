"""PPO with the APT extra loss terms and the concurrent estimator, on rsl-rl 5.5's ``PPO``.

Nothing of rsl-rl's update loop is copied. The subclass changes four things:

1. ``entropy_coef`` is fixed to 1: the actor's :class:`~apt_warp.rl.distribution.AptGaussianDistribution`
   returns, as its ``entropy``, the per-sample objective "weighted entropies minus the paper's
   regularisers", so ``- entropy_coef * entropy.mean()`` in rsl-rl's loss is exactly the extra terms.
2. The estimator is excluded from the PPO optimiser and trained by its own Adam on the same rollout
   (``storage.observations``: the "policy" and "estimator_target" groups), after the PPO epochs, with
   the same number of epochs and mini-batches. After the PPO epochs, so that the policy's input
   function does not change between the rollout and the PPO update (the first ratio is exactly 1).
3. ``act()`` stores a copy of the observations (the env may overwrite its buffers in ``step()``).
4. ``update()`` returns every term separately (``entropy`` is the plain entropy; ``entropy_latent``,
   ``mean_reg_aux``, ``latent_kl``, ``estimator``, ... unweighted), and then calls the registered
   ``post_update_hooks`` (the runner uses one to advance the env's reward-schedule iteration).

With ``sync_free_update`` the PPO epochs are this module's own loop instead of rsl-rl's: the same
mini-batches, losses, clipping and adaptive learning rate, but the losses are summed and the learning
rate is adapted on the device (a tensor learning rate in a fused Adam), so the update syncs the host
once, at its end, instead of four times per mini-batch (three ``.item()`` and the KL comparison).
``tests/test_rl_ppo.py`` pins it to rsl-rl's loop. With ``graphed_update`` as well, that loop's
mini-batch step is captured once as a CUDA graph and replayed (:mod:`apt_warp.rl.minibatch_step`);
with ``graphed_rollout`` the policy side of each rollout step is (:mod:`apt_warp.rl.rollout_step`).
"""

from __future__ import annotations

from collections.abc import Callable
from itertools import chain

import torch
import torch.nn as nn
from rsl_rl.algorithms import PPO
from rsl_rl.utils import resolve_optimizer

from apt_warp.rl.distribution import TERM_NAMES, AptGaussianDistribution
from apt_warp.rl.minibatch_step import EstimatorMiniBatchStep, PPOMiniBatchStep
from apt_warp.rl.models import AptActor
from apt_warp.rl.rollout_step import RolloutStep


class AptPPO(PPO):
    """rsl-rl ``PPO`` + APT regularisers (through the distribution) + concurrent estimator training."""

    def __init__(
        self,
        actor: AptActor,
        critic: nn.Module,
        storage,
        *,
        entropy_coef: float = 1.0,
        learning_rate: float = 3e-4,
        optimizer: str = "adam",
        estimator_learning_rate: float = 1e-3,
        estimator_max_grad_norm: float | None = 1.0,
        sync_free_update: bool = False,
        graphed_update: bool = False,
        graphed_rollout: bool = False,
        graph_capture_mode: str = "global",
        **kwargs,
    ) -> None:
        if not isinstance(actor, AptActor):
            raise TypeError(f"AptPPO needs an AptActor, got {type(actor).__name__}")
        if not isinstance(actor.distribution, AptGaussianDistribution):
            raise TypeError("AptPPO needs the actor's distribution_cfg to be AptGaussianDistribution")
        if entropy_coef != 1.0:
            raise ValueError("AptPPO: entropy_coef must stay 1.0; the per-component entropy coefficients and the "
                             "regulariser weights are arguments of AptGaussianDistribution (docs/teacher.md)")
        super().__init__(actor, critic, storage, entropy_coef=1.0, learning_rate=learning_rate,
                         optimizer=optimizer, **kwargs)
        est = {id(p) for p in actor.estimator_parameters()}
        ppo_params = [p for p in chain(self.actor.parameters(), self.critic.parameters()) if id(p) not in est]
        self.sync_free_update = bool(sync_free_update)
        self.graph_capture_mode = graph_capture_mode  # read by the captures of the update and rollout steps
        if graphed_update and not self.sync_free_update:
            raise ValueError("graphed_update graphs the sync-free update's step: set sync_free_update too")
        if self.sync_free_update:
            if optimizer not in ("adam", "adamw"):
                raise ValueError(f"sync_free_update needs the fused Adam or AdamW (a tensor learning rate), "
                                 f"not {optimizer!r}")
            unsupported = {"rnd": self.rnd, "symmetry": self.symmetry, "multi-GPU": self.is_multi_gpu,
                           "recurrent models": self.actor.is_recurrent or self.critic.is_recurrent,
                           "mixed precision": self.use_mixed_precision,
                           "per-mini-batch advantage normalisation": self.normalize_advantage_per_mini_batch}
            on = [k for k, v in unsupported.items() if v]
            if on:
                raise ValueError(f"sync_free_update does not implement {', '.join(on)}; turn it off")
            adam = resolve_optimizer(optimizer)
            self.optimizer = adam(ppo_params, lr=learning_rate, fused=True,  # type: ignore[call-arg]
                                  capturable=bool(graphed_update))
            self.minibatch_step = PPOMiniBatchStep(self, graphed=bool(graphed_update))
        else:
            self.optimizer = resolve_optimizer(optimizer)(ppo_params, lr=learning_rate)  # type: ignore[call-arg]
        # the sync-free loop's estimator Adam is fused too: the unfused one reads its step count on the host
        extra = {"fused": True, "capturable": bool(graphed_update)} if self.sync_free_update else {}
        self.estimator_optimizer = torch.optim.Adam(actor.estimator_parameters(), lr=estimator_learning_rate, **extra)
        self.estimator_max_grad_norm = estimator_max_grad_norm
        self.estimator_step = EstimatorMiniBatchStep(self, graphed=bool(graphed_update))
        self.post_update_hooks: list[Callable[[dict[str, float]], None]] = []
        self.rollout_step = RolloutStep(self, graphed=True) if graphed_rollout else None

    def act(self, obs):
        """rsl-rl's ``act`` keeps a *reference* to ``obs`` until ``process_env_step``; an env that packs its
        observation groups into persistent buffers (``AptEnv`` does) overwrites them in ``step()``, and
        the rollout would store s_{t+1} in place of s_t. Keep a copy instead."""
        if self.rollout_step is not None:  # graphed: the transition goes straight to the storage
            return self.rollout_step.act(obs)
        actions = super().act(obs)
        self.transition.observations = obs.clone()
        return actions

    def process_env_step(self, obs, rewards, dones, extras) -> None:
        if self.rollout_step is not None:
            self.rollout_step.process(rewards, dones, extras)
        else:
            super().process_env_step(obs, rewards, dones, extras)

    @property
    def distribution(self) -> AptGaussianDistribution:
        return self._raw_actor.distribution  # type: ignore[return-value]

    def update(self) -> dict[str, float]:
        dist = self.distribution
        self.estimator_optimizer.zero_grad(set_to_none=True)
        # both end with storage.clear(): it resets the cursor and keeps the data
        if self.sync_free_update:
            loss_dict = self.minibatch_step.run()
            terms = {k: loss_dict.pop(k) for k in (*TERM_NAMES, "policy_kl", "policy_kl_last") if k in loss_dict}
        else:
            dist.start_recording()
            try:
                loss_dict = super().update()
            finally:
                terms = dist.stop_recording()
        loss_dict["apt_objective"] = loss_dict.pop("entropy")  # mean of the distribution's "entropy"
        loss_dict["entropy"] = terms["entropy_latent"] + terms["entropy_aux"] + terms["entropy_gait"]
        loss_dict.update(terms)
        loss_dict.update(self.update_estimator())
        for hook in self.post_update_hooks:
            hook(loss_dict)
        return loss_dict

    def update_estimator(self) -> dict[str, float]:
        """Supervised estimator epochs on the last rollout; returns the mean of every loss part."""
        return self.estimator_step.run()

    def save(self) -> dict:
        saved = super().save()
        saved["estimator_optimizer_state_dict"] = self.estimator_optimizer.state_dict()
        return saved

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        load_iteration = super().load(loaded_dict, load_cfg, strict)
        if load_cfg is None or load_cfg.get("optimizer"):
            self.estimator_optimizer.load_state_dict(loaded_dict["estimator_optimizer_state_dict"])
        return load_iteration
