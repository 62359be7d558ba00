"""Behaviour cloning of the decoder trot onto the teacher actor (``train.py --task bc``; not in the paper).

The open-loop replay of a dataset trot cycle through the frozen decoders walks in Newton when it starts
in the cycle's state (``bench/decoder_probe.py``), and PPO from scratch at CPU scale does not find it.
This copies that trot onto the teacher actor (the real network: estimator, extero encoder, MLP) as a
closed-loop policy, the starting actor of ``--task teacher --init-policy`` (docs/teacher.md, "A cloned
trot as the starting actor"):

1. **Collect** (:func:`collect`). For each trot speed, flat worlds start from frames spread over the
   nearest dataset cycle (one phase per world) and replay it open loop for ``collect_s``. The executed
   action is the replay's plus Gaussian noise (``noise``, on latent and aux: DART-style, so the data
   shows the way back from small errors); the label is the noise-free replay action (gait logit
   :data:`TROT_LOGIT`: trot). Steps count while the world has not terminated; the first
   :data:`WARM_STEPS` fill the observation histories and are not recorded.
2. **Clone** (:func:`clone`). The actor of ``teacher_config(actor_preset)`` is fitted to the labels (MSE
   on the 29 action means; the concurrent estimator on the rollout's estimator targets, as in PPO),
   about 5 % of the worlds held out.
3. **Evaluate closed loop** (:func:`evaluate`). At the training speeds and held-out ones, worlds start in
   the cycle (``WARM_STEPS`` open-loop steps) and the cloned actor drives them for ``eval_s``; also from
   the env's default stance; beside the open-loop replay from the same starts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WARM_STEPS = 3  # open-loop steps after a start: the 2-steps-ago observation entries are real by then
TROT_LOGIT = -3.0  # sigmoid(-3) = 0.05 < 0.5: trot at every switch instant


@dataclass(frozen=True)
class BcConfig:
    """One behaviour-cloning run; the defaults are the shipped clone's (``pretrained/bc/``, PRESETS)."""

    speeds_m_s: tuple[float, ...] = (0.6, 0.8, 1.0, 1.2, 1.4)  # trot speeds collected [m/s]
    eval_speeds_m_s: tuple[float, ...] = (0.9, 1.3)  # held-out speeds, evaluated only [m/s]
    num_envs: int = 32  # worlds per collected speed
    collect_s: float = 3.0  # [s] of noisy replay per speed
    noise: float = 0.2  # std of the executed-action noise on latent and aux
    epochs: int = 40
    batch: int = 512
    learning_rate: float = 1e-3  # Adam, actor and estimator
    eval_envs: int = 16
    eval_s: float = 5.0  # [s] per closed-loop evaluation run; 0: no evaluation
    actor_preset: str = "default"  # teacher_config preset whose actor is cloned (networks of the paper)

    def __post_init__(self) -> None:
        if not self.speeds_m_s or min(self.num_envs, self.epochs, self.batch, self.eval_envs) < 1:
            raise ValueError("speeds_m_s must not be empty; num_envs, epochs, batch and eval_envs must be >= 1")
        if not (self.collect_s > 0 and self.noise >= 0 and self.learning_rate > 0 and self.eval_s >= 0):
            raise ValueError("collect_s and learning_rate must be > 0, noise and eval_s >= 0")


PRESETS: dict[str, dict] = {
    "pretrained": {},  # pretrained/bc/bc_policy.pt: 5 speeds x 32 worlds x 3 s, 40 epochs (2 min on 2 cores)
    # a CPU check in well under a minute: one speed, 4 worlds, 0.5 s, 5 epochs
    "default": {"speeds_m_s": (1.0,), "eval_speeds_m_s": (), "num_envs": 4, "collect_s": 0.5, "epochs": 5,
                "batch": 128, "eval_envs": 2, "eval_s": 0.5},
}


class Replay:
    """The open-loop replay of one cycle, each world at its own phase: ``action(t)`` [N, 29]."""

    def __init__(self, cyc: dict, mu: np.ndarray, env, phase0: np.ndarray) -> None:
        import torch

        from apt_warp.eval.replay import cycle_aux
        from apt_warp.layouts import ACTION

        n = cyc["length"]
        table = np.zeros((n, ACTION.dim), dtype=np.float32)
        table[:, ACTION["latent"]] = mu
        table[:, ACTION["aux"]] = cycle_aux(cyc, env)
        table[:, ACTION["gait_logit"]] = TROT_LOGIT
        self.table = torch.as_tensor(table)
        self.phase0 = torch.as_tensor(phase0, dtype=torch.long)
        self.length = n

    def action(self, t: int):
        return self.table[(self.phase0 + t) % self.length]


@dataclass
class Sources:
    """What a run reads: the motion dataset, the TVAE encoder and frozen decoders, the base env config."""

    dataset: object
    encoder: object
    decoders: object
    env_cfg: object = None  # EnvConfig the eval envs take their dynamics from (None: today's defaults)


def start_worlds(src: Sources, speed: float, num_envs: int, duration_s: float, seed: int):
    """An eval env whose worlds start spread over the phases of the trot cycle nearest ``speed``, its
    case, and the cycle's replay."""
    from apt_warp.eval.replay import cycle_of, encode_cycle, start_from_cycle
    from apt_warp.eval.rollout import EvalCase, make_eval_env

    cyc = cycle_of(src.dataset, "trot", speed)
    mu, _ = encode_cycle(src.encoder, src.decoders, cyc, "trot")
    case = EvalCase(vx_m_s=cyc["speed"], tau_dec_scale=1.0)
    env = make_eval_env(case, src.decoders, num_envs=num_envs, duration_s=duration_s, device="cpu", seed=seed,
                        trained=src.env_cfg)
    phase0 = (np.arange(num_envs) * cyc["length"]) // num_envs
    start_from_cycle(env, cyc["states"][phase0])
    return env, case, Replay(cyc, mu, env, phase0)


def collect(src: Sources, speed: float, cfg: BcConfig, seed: int, gen) -> dict:
    """Observations and labels of the noisy open-loop replay at one speed (alive steps only)."""
    import torch

    from apt_warp.eval.rollout import hold_commands
    from apt_warp.layouts import ACTION

    env, case, replay = start_worlds(src, speed, cfg.num_envs, cfg.collect_s, seed)
    steps = int(round(cfg.collect_s / env.cfg.policy_dt_s))
    noisy = torch.zeros(ACTION.dim, dtype=torch.bool)
    noisy[ACTION["latent"]] = True
    noisy[ACTION["aux"]] = True
    alive = torch.ones(env.num_envs, dtype=torch.bool)
    rec: dict[str, list] = {"policy": [], "extero": [], "estimator_target": [], "label": [], "world": []}
    obs = env.get_observations()
    for t in range(steps):
        label = replay.action(t)
        executed = label + cfg.noise * torch.randn(label.shape, generator=gen) * noisy
        if t >= WARM_STEPS:
            keep = alive.clone()
            for k in ("policy", "extero", "estimator_target"):
                rec[k].append(obs[k][keep].clone())
            rec["label"].append(label[keep])
            rec["world"].append(torch.nonzero(keep).view(-1))
        obs, _, done, _ = env.step(executed)
        hold_commands(env, case)
        alive &= ~done
    out = {k: torch.cat(v) for k, v in rec.items()}
    out["alive_share"] = float(alive.float().mean())
    return out


def collect_all(src: Sources, cfg: BcConfig, seed: int) -> tuple[dict, list[dict]]:
    """The samples of every speed in one dict (worlds of different speeds stay distinct for the split),
    and per speed (speed, samples, share of worlds alive at the end)."""
    import torch

    gen = torch.Generator().manual_seed(seed)
    parts, collected = [], []
    for speed in cfg.speeds_m_s:
        d = collect(src, speed, cfg, seed, gen)
        d["world"] = d["world"] + 1000 * len(parts)
        collected.append({"speed_m_s": speed, "samples": int(d["label"].shape[0]), "alive_share": d["alive_share"]})
        print(f"[bc] collected {collected[-1]}", flush=True)
        parts.append(d)
    keys = ("policy", "extero", "estimator_target", "label", "world")
    return {k: torch.cat([d[k] for d in parts]) for k in keys}, collected


def clone(data: dict, cfg: BcConfig, seed: int) -> tuple:
    """Fit the teacher actor of ``cfg.actor_preset`` to the labels; returns (actor in eval mode, the
    rsl-rl train_cfg it was built from, per-epoch losses)."""
    import torch
    import torch.nn.functional as F
    from tensordict import TensorDict

    from apt_warp.export.policy_io import build_actor
    from apt_warp.rl.config import teacher_config

    torch.manual_seed(seed)
    train_cfg = teacher_config(cfg.actor_preset).train_cfg()
    actor = build_actor(train_cfg)
    val = (data["world"] % 20) == 0  # about 5 % of the worlds held out
    idx_tr, idx_va = torch.nonzero(~val).view(-1), torch.nonzero(val).view(-1)

    def obs_of(idx):
        return TensorDict({"policy": data["policy"][idx], "extero": data["extero"][idx]}, batch_size=[len(idx)])

    actor.update_normalization(obs_of(idx_tr))  # the normalisers see the training rows once
    est_params = set(actor.estimator_parameters())
    opt = torch.optim.Adam([p for p in actor.parameters() if p not in est_params], lr=cfg.learning_rate)
    opt_est = torch.optim.Adam(actor.estimator_parameters(), lr=cfg.learning_rate)
    history = []
    for epoch in range(cfg.epochs):
        perm = idx_tr[torch.randperm(len(idx_tr))]
        tot, cnt = 0.0, 0
        for i in range(0, len(perm), cfg.batch):
            b = perm[i:i + cfg.batch]
            est = actor.estimator_loss(data["policy"][b], data["estimator_target"][b])["estimator"]
            opt_est.zero_grad()
            est.backward()
            opt_est.step()
            loss = F.mse_loss(actor(obs_of(b)), data["label"][b])
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot, cnt = tot + loss.item() * len(b), cnt + len(b)
        with torch.no_grad():
            v = float(F.mse_loss(actor(obs_of(idx_va)), data["label"][idx_va])) if len(idx_va) else float("nan")
        history.append({"epoch": epoch + 1, "train_mse": tot / cnt, "val_mse": v, "estimator": est.item()})
        print(f"[bc] epoch {epoch + 1}/{cfg.epochs}: action MSE train {tot / cnt:.4f} val {v:.4f}", flush=True)
    return actor.eval(), train_cfg, history


def evaluate(src: Sources, speed: float, start: str, driver: str, actor, cfg: BcConfig, seed: int) -> dict:
    """One closed-loop run of ``eval_s``: ``driver`` 'bc' (``actor``, obs -> action) or 'replay' (open
    loop); ``start`` 'cycle' (worlds in the cycle's phases) or 'stance' (the env's reset)."""
    import torch

    from apt_warp.eval.replay import RewardTally, rollout_row
    from apt_warp.eval.rollout import EvalCase, make_eval_env, rollout

    if start == "cycle":
        env, case, replay = start_worlds(src, speed, cfg.eval_envs, cfg.eval_s, seed + 1)
    else:
        case = EvalCase(vx_m_s=speed, tau_dec_scale=1.0)
        env = make_eval_env(case, src.decoders, num_envs=cfg.eval_envs, duration_s=cfg.eval_s, device="cpu",
                            seed=seed + 1, trained=src.env_cfg)
        replay = None
    t = [0]

    def policy(obs):
        k = t[0]
        t[0] += 1
        if replay is not None and (driver == "replay" or k < WARM_STEPS):
            return replay.action(k)
        with torch.no_grad():
            return actor(obs)

    tally = RewardTally(env)
    out = rollout(tally, policy, case, int(round(cfg.eval_s / env.cfg.policy_dt_s)))
    return {"speed_m_s": round(float(case.vx_m_s), 3), "start": start, "driver": driver,
            **rollout_row(env, tally, out)}


def eval_rows(src: Sources, actor, cfg: BcConfig, seed: int) -> list[dict]:
    """:func:`evaluate` of the replay and the clone from the cycle, and the clone from the stance, at every
    training and held-out speed."""
    rows = []
    for speed in sorted(set(cfg.speeds_m_s) | set(cfg.eval_speeds_m_s)):
        for start, driver in (("cycle", "replay"), ("cycle", "bc"), ("stance", "bc")):
            rows.append(evaluate(src, speed, start, driver, actor, cfg, seed))
            rows[-1]["held_out"] = speed not in cfg.speeds_m_s
            print(f"[bc] {rows[-1]}", flush=True)
    return rows
