"""The teacher actor: exteroceptive encoder + concurrent estimator + policy MLP (paper, SPEC 6-7).

Data flow of :class:`AptActor` (obs groups "policy" [N,171] and "extero" [N,255])::

    policy (estimated slots zeroed) --estimator_normalizer--> estimator MLP --> 12 estimates
    policy with the estimates (contact logits -> sigmoid) written into the placeholder slots
        ++ extero --obs_normalizer (rsl-rl EmpiricalNormalization, 426-d)--> split 171 | 255
    171 ++ extero_encoder(255) (MLP 128-64-32, ReLU, tanh out) = 203 --MLP 512-256-128--> 29

The estimates enter the actor detached (the policy gradient never trains the estimator); the
estimator is trained by :class:`apt_warp.rl.ppo.AptPPO` on the rollout's "estimator_target"
group. The critic is a plain rsl-rl ``MLPModel`` on the "critic" group (raw 255 + truths).
"""

from __future__ import annotations

import copy

import torch
import torch.nn as nn
import torch.nn.functional as F
from rsl_rl.models import MLPModel
from rsl_rl.modules import MLP, EmpiricalNormalization, HiddenState
from tensordict import TensorDict

from apt_warp.layouts import ACTION, ESTIMATED_FIELDS, ESTIMATOR_TARGET, EXTERO, EXTERO_LATENT_DIM, POLICY

CONTACT_FIELD = "foot_contact"  # the estimator outputs logits there; the policy sees sigmoid(logit)


def estimated_slots_mask() -> torch.Tensor:
    """[171] bool: the POLICY columns the concurrent estimator fills (zero placeholders in the env)."""
    mask = torch.zeros(POLICY.dim, dtype=torch.bool)
    for f in ESTIMATED_FIELDS:
        mask[POLICY[f]] = True
    return mask


class AptActor(MLPModel):
    """rsl-rl ``MLPModel`` whose latent is [policy with estimates (171), extero latent (32)] = 203.

    Extra arguments over ``MLPModel``: ``extero_hidden_dims`` (encoder hidden layers; output
    :data:`EXTERO_LATENT_DIM` with tanh), ``estimator_hidden_dims``, and the group names.
    """

    def __init__(
        self,
        obs: TensorDict,
        obs_groups: dict[str, list[str]],
        obs_set: str,
        output_dim: int,
        hidden_dims: tuple[int, ...] | list[int] = (512, 256, 128),  # paper
        activation: str = "relu",  # paper
        obs_normalization: bool = True,
        distribution_cfg: dict | None = None,
        extero_hidden_dims: tuple[int, ...] | list[int] = (128, 64),  # paper: 128-64-32, tanh out
        estimator_hidden_dims: tuple[int, ...] | list[int] = (256, 128),  # our choice (docs/teacher.md)
        policy_group: str = "policy",
        extero_group: str = "extero",
        estimator_target_group: str = "estimator_target",
        aux_init_bias: list[float] | None = None,
    ) -> None:
        self.policy_group, self.extero_group = policy_group, extero_group
        self.estimator_target_group = estimator_target_group
        super().__init__(obs, obs_groups, obs_set, output_dim, hidden_dims, activation, obs_normalization,
                         distribution_cfg)
        self.extero_encoder = MLP(EXTERO.dim, EXTERO_LATENT_DIM, extero_hidden_dims, activation, last_activation="tanh")
        self.estimator = MLP(POLICY.dim, ESTIMATOR_TARGET.dim, estimator_hidden_dims, activation)
        self.estimator_normalizer = EmpiricalNormalization(POLICY.dim) if obs_normalization else nn.Identity()
        self.register_buffer("estimated_mask", estimated_slots_mask(), persistent=False)
        # estimator output / target column -> policy column, in ESTIMATOR_TARGET order
        cols = torch.cat([torch.arange(POLICY[f].start, POLICY[f].stop) for f in ESTIMATOR_TARGET.names()])
        self.register_buffer("estimate_columns", cols, persistent=False)
        contact = torch.zeros(ESTIMATOR_TARGET.dim, dtype=torch.bool)
        contact[ESTIMATOR_TARGET[CONTACT_FIELD]] = True
        self.register_buffer("contact_mask", contact, persistent=False)
        # integer columns, not the mask: a boolean index syncs the host (no CUDA-graph capture)
        self.register_buffer("noncontact_columns", torch.nonzero(~contact).flatten(), persistent=False)
        if aux_init_bias is not None:  # shift the initial mean aux action (TeacherConfig.aux_stance_init)
            last = [m for m in self.mlp.modules() if isinstance(m, nn.Linear)][-1]
            with torch.no_grad():
                last.bias[ACTION["aux"]] = torch.as_tensor(aux_init_bias, dtype=last.bias.dtype)

    # ------------------------------------------------------------------ MLPModel hooks
    def _get_obs_dim(self, obs: TensorDict, obs_groups: dict[str, list[str]], obs_set: str) -> tuple[list[str], int]:
        want = [self.policy_group, self.extero_group]
        if sorted(obs_groups[obs_set]) != sorted(want):
            raise ValueError(f"AptActor needs obs_groups[{obs_set!r}] = {want}, got {obs_groups[obs_set]}")
        for group, layout in ((self.policy_group, POLICY), (self.extero_group, EXTERO)):
            shape = tuple(obs[group].shape)
            if len(shape) != 2 or shape[-1] != layout.dim:
                raise ValueError(f"observation group {group!r} must be [N, {layout.dim}] ({layout.name} layout), "
                                 f"got {list(shape)}")
        return want, POLICY.dim + EXTERO.dim

    def _get_latent_dim(self) -> int:
        return POLICY.dim + EXTERO_LATENT_DIM  # 203 (S1)

    def get_latent(self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state: HiddenState = None
                   ) -> torch.Tensor:
        p, e = self.normalized_parts(obs)
        return torch.cat([p, self.extero_encoder(e)], dim=-1)

    def update_normalization(self, obs: TensorDict) -> None:
        """Update both normalisers; the policy part is seen with the estimates filled in (as in forward)."""
        if not self.obs_normalization:
            return
        policy = obs[self.policy_group]
        with torch.no_grad():
            filled = self.fill_estimates(policy)
        self.obs_normalizer.update(torch.cat([filled, obs[self.extero_group]], dim=-1))  # type: ignore[operator]
        self.estimator_normalizer.update(self._zero_estimated(policy))  # type: ignore[operator]

    # ------------------------------------------------------------------ estimator
    def _zero_estimated(self, policy: torch.Tensor) -> torch.Tensor:
        return policy.masked_fill(self.estimated_mask, 0.0)

    def estimator_output(self, policy: torch.Tensor) -> torch.Tensor:
        """Raw estimator output [N, 12] in ESTIMATOR_TARGET order (contacts as logits), with gradient."""
        return self.estimator(self.estimator_normalizer(self._zero_estimated(policy)))

    def estimates(self, policy: torch.Tensor) -> torch.Tensor:
        """Estimates [N, 12] in ESTIMATOR_TARGET order, contact probabilities in [0, 1]; no gradient."""
        with torch.no_grad():
            out = self.estimator_output(policy)
            return torch.where(self.contact_mask, torch.sigmoid(out), out)

    def fill_estimates(self, policy: torch.Tensor) -> torch.Tensor:
        """The policy group with the estimator's (detached) estimates in the placeholder slots."""
        filled = policy.clone()
        filled[..., self.estimate_columns] = self.estimates(policy).to(policy.dtype)
        return filled

    def estimator_loss(self, policy: torch.Tensor, target: torch.Tensor) -> dict[str, torch.Tensor]:
        """MSE on base velocity, base height and foot heights; BCE on contact; ``estimator`` = their sum.

        Each part is the mean over the batch and the part's dims; the target is ESTIMATOR_TARGET.
        """
        out = self.estimator_output(policy)
        parts: dict[str, torch.Tensor] = {}
        for f in ESTIMATOR_TARGET.names():
            sl = ESTIMATOR_TARGET[f]
            if f == CONTACT_FIELD:
                parts[f"estimator_{f}_bce"] = F.binary_cross_entropy_with_logits(out[..., sl], target[..., sl])
            else:
                parts[f"estimator_{f}_mse"] = F.mse_loss(out[..., sl], target[..., sl])
        cont = self.noncontact_columns
        total = F.mse_loss(out[..., cont], target[..., cont]) + parts[f"estimator_{CONTACT_FIELD}_bce"]
        return {"estimator": total, **parts}

    # ------------------------------------------------------------------ helpers
    def _normalized_input(self, obs: TensorDict) -> torch.Tensor:
        policy = obs[self.policy_group]
        return self.obs_normalizer(torch.cat([self.fill_estimates(policy), obs[self.extero_group]], dim=-1))

    def normalized_parts(self, obs: TensorDict) -> tuple[torch.Tensor, torch.Tensor]:
        """(policy with the estimates [N, 171], extero [N, 255]), normalised as ``forward`` sees them."""
        return self._normalized_input(obs).split([POLICY.dim, EXTERO.dim], dim=-1)

    def extero_latent(self, obs: TensorDict) -> torch.Tensor:
        """The teacher's 32-d exteroceptive latent (the student's regression target)."""
        return self.extero_encoder(self.normalized_parts(obs)[1])

    def act_from_normalized(self, policy_normalized: torch.Tensor, extero_latent: torch.Tensor) -> torch.Tensor:
        """The deterministic action [N, 29] from the normalised policy part (:meth:`normalized_parts`) and a
        32-d extero latent."""
        out = self.mlp(torch.cat([policy_normalized, extero_latent], dim=-1))
        return out if self.distribution is None else self.distribution.deterministic_output(out)

    def act_from_extero_latent(self, policy: torch.Tensor, extero_latent: torch.Tensor) -> torch.Tensor:
        """The deterministic action [N, 29] with ``extero_latent`` [N, 32] (the student's) in place of the
        encoder's output; the policy group [N, 171] is filled and normalised as in ``forward``."""
        filled = self.fill_estimates(policy)
        pad = filled.new_zeros(*filled.shape[:-1], EXTERO.dim)  # the normaliser is per element: any extero will do
        return self.act_from_normalized(self.obs_normalizer(torch.cat([filled, pad], dim=-1))[..., :POLICY.dim],
                                        extero_latent)

    def estimator_parameters(self) -> list[nn.Parameter]:
        return list(self.estimator.parameters())

    # ------------------------------------------------------------------ export
    def as_jit(self) -> nn.Module:
        return AptActorExport(self)

    def as_onnx(self, verbose: bool = False) -> nn.Module:
        return AptActorExport(self)


class AptActorExport(nn.Module):
    """Deterministic actor for export: ``forward(policy [N,171], extero [N,255]) -> action mean [N,29]``.

    rsl-rl's stock exporters copy only ``obs_normalizer`` and ``mlp`` and would silently drop the
    encoder and the estimator; this module holds copies of all of them.
    """

    is_recurrent: bool = False

    def __init__(self, actor: AptActor) -> None:
        super().__init__()
        self.estimator_normalizer = copy.deepcopy(actor.estimator_normalizer)
        self.estimator = copy.deepcopy(actor.estimator)
        self.obs_normalizer = copy.deepcopy(actor.obs_normalizer)
        self.extero_encoder = copy.deepcopy(actor.extero_encoder)
        self.mlp = copy.deepcopy(actor.mlp)
        if actor.distribution is not None:
            self.deterministic_output = actor.distribution.as_deterministic_output_module()
        else:
            self.deterministic_output = nn.Identity()
        self.register_buffer("keep", (~actor.estimated_mask).float().clone())
        scatter = torch.zeros(ESTIMATOR_TARGET.dim, POLICY.dim)
        scatter[torch.arange(ESTIMATOR_TARGET.dim), actor.estimate_columns.cpu()] = 1.0
        self.register_buffer("scatter", scatter)  # estimate -> policy column, as a matmul (export friendly)
        self.register_buffer("contact", actor.contact_mask.float().clone())
        self.policy_dim = POLICY.dim

    def _normalized(self, policy: torch.Tensor, extero: torch.Tensor) -> torch.Tensor:
        """[policy with the estimates, extero], normalised: [N, 171 + 255]."""
        zeroed = policy * self.keep
        raw = self.estimator(self.estimator_normalizer(zeroed))
        est = self.contact * torch.sigmoid(raw) + (1.0 - self.contact) * raw
        return self.obs_normalizer(torch.cat([zeroed + est @ self.scatter, extero], dim=-1))

    def forward(self, policy: torch.Tensor, extero: torch.Tensor) -> torch.Tensor:
        x = self._normalized(policy, extero)
        return self.act_from_normalized(x[:, : self.policy_dim], self.extero_encoder(x[:, self.policy_dim :]))

    def act_from_normalized(self, policy_normalized: torch.Tensor, extero_latent: torch.Tensor) -> torch.Tensor:
        return self.deterministic_output(self.mlp(torch.cat([policy_normalized, extero_latent], dim=-1)))

    def act_from_extero_latent(self, policy: torch.Tensor, extero_latent: torch.Tensor) -> torch.Tensor:
        """The action mean [N, 29] with a 32-d extero latent (the student's) in place of the encoder's."""
        pad = policy.new_zeros(policy.shape[0], EXTERO.dim)  # the normaliser is per element: any extero will do
        return self.act_from_normalized(self._normalized(policy, pad)[:, : self.policy_dim], extero_latent)

    @torch.jit.export
    def reset(self) -> None:
        pass

    def get_dummy_inputs(self) -> tuple[torch.Tensor, torch.Tensor]:
        return (torch.zeros(1, POLICY.dim), torch.zeros(1, EXTERO.dim))

    @property
    def input_names(self) -> list[str]:
        return ["policy", "extero"]

    @property
    def output_names(self) -> list[str]:
        return ["actions"]
