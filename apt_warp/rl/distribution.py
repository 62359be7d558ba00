"""The APT action head: a diagonal Gaussian over the 29-d action (latent 16, aux 12, gait logit 1).

Paper, "Actor and critic neural network" and "Reinforcement learning with action pretrained
transformer" (SPEC 7):

* every component has its own learned, state-independent log-std; initial variance 1, except the
  gait logit whose initial variance is 2 (log-std 0.5 log 2);
* entropy bonus with coefficient 0.001 on the latent and aux components and 0 on the gait logit;
* mean regularisation E||mu||^2 on aux (1e-5) and on the gait logit (5e-4);
* latent-action KL to N(0, I): 0.5 sum_i (mu_i^2 + sigma_i^2 - log sigma_i^2 - 1), weight 2.5e-6.

How these reach the PPO loss. rsl-rl 5.5's ``PPO.update`` builds its loss inline as
``surrogate + value_coef * value - entropy_coef * actor.output_entropy.mean()`` and the actor's
``output_entropy`` is this distribution's :attr:`entropy`. So :attr:`entropy` returns, per sample,

    B = sum_k c_k H_k  -  lambda_aux ||mu_aux||^2  -  lambda_gait mu_gait^2  -  lambda_kl KL(latent)

and :class:`apt_warp.rl.ppo.AptPPO` runs PPO with ``entropy_coef = 1``: ``-mean(B)`` is then exactly
the sum of the paper's extra terms, with no copy of rsl-rl's update loop. The plain (unweighted)
entropy is :attr:`plain_entropy`; each term is available from :meth:`terms` and is recorded for
logging while :meth:`start_recording` is active. ``tests/test_rl_ppo.py`` pins this contract.
"""

from __future__ import annotations

import math

import torch
from rsl_rl.modules.distribution import GaussianDistribution
from torch.distributions import Normal

from apt_warp.layouts import ACTION

_HALF_LOG_2PI_E = 0.5 * math.log(2.0 * math.pi * math.e)

TERM_NAMES: tuple[str, ...] = (
    "entropy_latent",
    "entropy_aux",
    "entropy_gait",
    "mean_reg_aux",
    "mean_reg_gait",
    "latent_kl",
)


class AptGaussianDistribution(GaussianDistribution):
    """Gaussian with per-component log-std over :data:`apt_warp.layouts.ACTION`; see the module doc.

    Coefficients are plain floats (not saved in checkpoints: the config decides them).
    """

    def __init__(
        self,
        output_dim: int,
        init_var_latent: float = 1.0,  # paper: all log-variances start at 0
        init_var_aux: float = 1.0,
        init_var_gait: float = 2.0,  # paper: gait-logit log-variance log(2)
        entropy_coef_latent: float = 1e-3,  # S4 / paper
        entropy_coef_aux: float = 1e-3,
        entropy_coef_gait: float = 0.0,  # paper: "zero for the gait selection logit"
        mean_reg_coef_aux: float = 1e-5,  # paper
        mean_reg_coef_gait: float = 5e-4,  # paper
        latent_kl_coef: float = 2.5e-6,  # paper
        std_range: tuple[float, float] = (1e-6, 1e6),
    ) -> None:
        if output_dim != ACTION.dim:
            raise ValueError(f"AptGaussianDistribution models the {ACTION.dim}-d APT action {ACTION.names()}, "
                             f"got output_dim {output_dim}")
        for name, v in (("init_var_latent", init_var_latent), ("init_var_aux", init_var_aux),
                        ("init_var_gait", init_var_gait)):
            if not v > 0:
                raise ValueError(f"{name} must be > 0, got {v}")
        super().__init__(output_dim, init_std=1.0, std_range=std_range, std_type="log", learn_std=True)
        self.slices = {"latent": ACTION["latent"], "aux": ACTION["aux"], "gait": ACTION["gait_logit"]}
        var = torch.empty(output_dim)
        var[self.slices["latent"]] = init_var_latent
        var[self.slices["aux"]] = init_var_aux
        var[self.slices["gait"]] = init_var_gait
        with torch.no_grad():
            self.log_std_param.copy_(0.5 * torch.log(var))
        self.entropy_coefs = {"latent": float(entropy_coef_latent), "aux": float(entropy_coef_aux),
                              "gait": float(entropy_coef_gait)}
        self.mean_reg_coefs = {"aux": float(mean_reg_coef_aux), "gait": float(mean_reg_coef_gait)}
        self.latent_kl_coef = float(latent_kl_coef)
        # term_means' map: (term, row of its per-component stack, component) -> weight; a buffer, so it moves with .to()
        term_map = torch.zeros(len(TERM_NAMES), 3, output_dim)
        for row, (part, k) in enumerate((("latent", 0), ("aux", 0), ("gait", 0), ("aux", 1), ("gait", 1))):
            term_map[row, k, self.slices[part]] = 1.0
        term_map[TERM_NAMES.index("latent_kl"), 1:, self.slices["latent"]] = 0.5
        self.register_buffer("_term_map", term_map.flatten(1), persistent=False)  # checkpoints stay rsl-rl's
        self._weights: tuple[tuple[float, ...], torch.Tensor] | None = None
        self._log_std: torch.Tensor | None = None
        self._record: dict[str, torch.Tensor] | None = None
        self._record_n = 0
        self._record_kl: list[torch.Tensor] = []  # batch-mean KL of every kl_divergence call

    def reset_std(self, part: str, var: float) -> tuple[float, float]:
        """Set the std of one part ('latent', 'aux', 'gait') to sqrt(``var``); returns the (old, new) std
        of its first component. A warm start whose gait std has collapsed samples one gait only."""
        if not var > 0:
            raise ValueError(f"var must be > 0, got {var}")
        sl = self.slices[part]
        old = float(self.log_std_param.detach()[sl].flatten()[0].exp())
        with torch.no_grad():
            self.log_std_param[sl] = 0.5 * math.log(var)
        return old, math.sqrt(var)

    # ------------------------------------------------------------------ rsl-rl interface
    def update(self, mlp_output: torch.Tensor) -> None:
        """Mean = MLP output; std = exp(clamped log-std parameter), one per action component."""
        self._log_std = self.log_std_param.clamp(self.log_std_range[0], self.log_std_range[1])
        self._distribution = Normal(mlp_output, torch.exp(self._log_std))

    def sample(self) -> torch.Tensor:
        """mu + sigma * N(0, I), the draws torch.normal makes, without its check that every sigma is >= 0:
        that check reads a device value on the host, which invalidates a CUDA-graph capture (the graphed
        update and rollout on the H100, ``experiments/results/graph_capture_probe_h100.json``); sigma is an
        exponential here, so it is always positive."""
        d = self._distribution
        if d is None:
            raise RuntimeError("call update(mlp_output) first")
        with torch.no_grad():
            return torch.randn_like(d.mean).mul_(d.stddev).add_(d.mean)

    @property
    def entropy(self) -> torch.Tensor:
        """Per-sample objective B that PPO maximises with ``entropy_coef = 1`` (see the module doc)."""
        t = self.terms()
        if self._record is not None:
            for k, v in t.items():
                self._record[k] = self._record.get(k, 0.0) + v.detach().mean()
            self._record_n += 1
        return self.objective(t)

    def objective(self, t: dict[str, torch.Tensor]) -> torch.Tensor:
        """B of the module doc from :meth:`terms` (not recorded)."""
        c, m = self.entropy_coefs, self.mean_reg_coefs
        bonus = c["latent"] * t["entropy_latent"] + c["aux"] * t["entropy_aux"] + c["gait"] * t["entropy_gait"]
        penalty = m["aux"] * t["mean_reg_aux"] + m["gait"] * t["mean_reg_gait"] + self.latent_kl_coef * t["latent_kl"]
        return bonus - penalty

    def objective_weights(self) -> torch.Tensor:
        """[6] weights w of B = w . terms in TERM_NAMES order, on the head's device; kept while the
        coefficients stay the same, so that a CUDA graph captured after the first call reads the same tensor."""
        c, m = self.entropy_coefs, self.mean_reg_coefs
        key = (c["latent"], c["aux"], c["gait"], -m["aux"], -m["gait"], -self.latent_kl_coef)
        if self._weights is None or self._weights[0] != key:
            self._weights = key, torch.tensor(key, dtype=self._term_map.dtype, device=self._term_map.device)
        return self._weights[1]

    def term_means(self) -> torch.Tensor:
        """[6] batch means of :meth:`terms` in TERM_NAMES order, in a dozen kernels instead of a hundred
        (forward and backward): the entropies and the latent KL's sigma part do not depend on the sample,
        and the mean regularisers are linear in the batch mean of mu^2."""
        if self._distribution is None or self._log_std is None:
            raise RuntimeError("call update(mlp_output) first")
        mu, ls = self._distribution.mean, self._log_std
        msq = mu.square().reshape(-1, mu.shape[-1]).mean(0)
        per_component = torch.stack([_HALF_LOG_2PI_E + ls, msq, torch.exp(2.0 * ls) - 2.0 * ls - 1.0])
        return self._term_map @ per_component.flatten()

    def kl_divergence(self, old_params: tuple[torch.Tensor, ...], new_params: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """rsl-rl's KL(old || new), recorded while recording: PPO's adaptive schedule changes the lr after
        every mini-batch, so the end-of-update lr alone says little; the KL it reacts to says more."""
        kl = super().kl_divergence(old_params, new_params)
        if self._record is not None:
            self._record_kl.append(kl.detach().mean())
        return kl

    # ------------------------------------------------------------------ the terms
    @property
    def plain_entropy(self) -> torch.Tensor:
        """Differential entropy of the whole 29-d Gaussian, per sample (what rsl-rl usually logs)."""
        return self._distribution.entropy().sum(dim=-1)  # type: ignore[union-attr]

    def terms(self) -> dict[str, torch.Tensor]:
        """Unweighted per-sample terms (shape = batch shape) of the current distribution.

        ``entropy_*``: sum over the component's dims of 0.5 log(2 pi e) + log sigma_i;
        ``mean_reg_*``: ||mu||^2 over the component; ``latent_kl``: KL(N(mu, sigma^2) || N(0, I))
        over the 16 latent dims.
        """
        if self._distribution is None or self._log_std is None:
            raise RuntimeError("call update(mlp_output) first")
        mu = self._distribution.mean
        log_std = self._log_std.expand_as(mu)
        s = self.slices
        h = _HALF_LOG_2PI_E + log_std
        lat_mu, lat_ls = mu[..., s["latent"]], log_std[..., s["latent"]]
        return {
            "entropy_latent": h[..., s["latent"]].sum(-1),
            "entropy_aux": h[..., s["aux"]].sum(-1),
            "entropy_gait": h[..., s["gait"]].sum(-1),
            "mean_reg_aux": mu[..., s["aux"]].square().sum(-1),
            "mean_reg_gait": mu[..., s["gait"]].square().sum(-1),
            "latent_kl": 0.5 * (lat_mu.square() + torch.exp(2.0 * lat_ls) - 2.0 * lat_ls - 1.0).sum(-1),
        }

    # ------------------------------------------------------------------ logging
    def start_recording(self) -> None:
        """Accumulate the batch mean of every term each time :attr:`entropy` is read, and of the KL each
        time :meth:`kl_divergence` is called."""
        self._record, self._record_n, self._record_kl = {}, 0, []

    def stop_recording(self) -> dict[str, float]:
        """Stop recording; mean of every term over the reads since :meth:`start_recording`, plus
        ``policy_kl`` (mean KL(old || new) over the mini-batches) and ``policy_kl_last`` (the last
        mini-batch's: how far the whole update moved the policy) when the KL was computed."""
        rec, n, kl = self._record or {}, self._record_n, self._record_kl
        self._record, self._record_n, self._record_kl = None, 0, []
        out = {k: float(v) / n for k, v in rec.items()} if n else {}
        if kl:
            out.update(policy_kl=float(torch.stack(kl).mean()), policy_kl_last=float(kl[-1]))
        return out
