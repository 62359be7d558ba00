"""How a step's weighted S3 terms become its reward (``RewardConfig.composition``); shared by the env and the
probes that recompose recorded terms under another setting (``experiments/gait_reward_terms.py``)."""

from __future__ import annotations

import torch


def compose_reward(weighted, composed, composition: str, temperature_per_s: float, policy_dt_s: float):
    """The reward of each row of ``weighted`` [N, K] (weighted terms of one policy step, not per second).

    ``composed`` [K] is 1 for the terms that are composed and 0 for those added as they are (termination and
    ``RewardConfig.additive_terms``). 'exp': r_pos * exp(r_neg / T), with r_neg the composed negative part per
    second; 'clip': the composed sum clipped at 0; 'sum': the plain sum. The added terms come on top."""
    others = weighted * composed
    added = (weighted - others).sum(dim=-1)
    if composition == "exp":  # positive part damped by the penalties: >= 0 and smooth
        neg_per_s = others.clamp(max=0.0).sum(dim=-1) / policy_dt_s
        rest = others.clamp(min=0.0).sum(dim=-1) * torch.exp(neg_per_s / temperature_per_s)
    else:  # 'clip' is legged_gym's only_positive_rewards
        rest = others.sum(dim=-1)
        if composition == "clip":
            rest = rest.clamp(min=0.0)
    return rest + added  # the termination penalty is never composed
