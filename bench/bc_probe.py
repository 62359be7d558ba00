"""Can the teacher actor learn the decoder trot by imitation, and does the learnt trot run closed loop?

    python -m bench.bc_probe            # CPU: 5 trot speeds x 32 worlds, a few minutes

Not in the paper. ``experiments/decoder_probe.py`` showed that the open-loop replay of a dataset trot
cycle through the frozen decoders (the cycle's latents, and aux moving the PD target onto the cycle's
joint angles) walks in Newton when it starts in the cycle's state, and that PPO from scratch at CPU
scale does not find it. This probe asks whether the teacher actor (the real network: estimator,
extero encoder, MLP) can represent that trot as a closed-loop policy:

1. **Collect.** For each trot speed, ``--num-envs`` flat worlds start from frames spread over the
   nearest dataset cycle (one phase per world) and replay it open loop for ``--collect-s``. The
   executed action is the replay's plus Gaussian noise (``--noise``, on latent and aux: DART-style,
   so the data shows how to come back from small errors); the label is the noise-free replay action
   (gait logit -3: trot). Steps count while the world has not terminated; the first
   ``WARM_STEPS`` steps fill the observation histories and are not recorded.
2. **Clone.** The actor of ``teacher_config("default")`` is fitted to the labels (MSE on the 29
   action means; the concurrent estimator on the rollout's estimator targets, as in PPO), 95 / 5
   split by world.
3. **Evaluate closed loop.** At each training speed and at held-out speeds in between, worlds start
   in the cycle as above (``WARM_STEPS`` open-loop steps) and the cloned actor drives them for
   ``--eval-s``; also from the env's default stance. Reported beside the open-loop replay from the same
   starts: share alive, forward speed, the env's reward and linear-velocity tracking per second.

The cloned actor is written as a teacher policy file (``--save``, default
``artifacts/bc/bc_policy.pt``): ``train.py --task eval --checkpoint`` reads it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from apt_warp.trajopt.io import DEFAULT_PATH as DEFAULT_DATASET  # noqa: E402
from bench.common import RESULTS_DIR, card_tag, device_name, print_table, write_json  # noqa: E402
from experiments.decoder_probe import (RewardTally, cycle_aux, cycle_of, encode_cycle, rollout_row,  # noqa: E402
                                 start_from_cycle)

WARM_STEPS = 3  # open-loop steps after a start: the 2-steps-ago observation entries are real by then
TROT_LOGIT = -3.0  # sigmoid(-3) = 0.05 < 0.5: trot at every switch instant


class Replay:
    """The open-loop replay of one cycle, each world at its own phase: ``action(t)`` [N, 29]."""

    def __init__(self, cyc: dict, mu: np.ndarray, env, phase0: np.ndarray) -> None:
        import torch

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


def start_worlds(gait: str, speed: float, ds, encoder, decoders, num_envs: int, duration_s: float, seed: int):
    """An eval env whose worlds start spread over the cycle's phases, and the cycle's replay."""
    from apt_warp.eval.rollout import EvalCase, make_eval_env

    cyc = cycle_of(ds, gait, speed)
    mu, _ = encode_cycle(encoder, decoders, cyc, gait)
    case = EvalCase(vx_m_s=cyc["speed"], tau_dec_scale=1.0)
    env = make_eval_env(case, decoders, num_envs=num_envs, duration_s=duration_s, device="cpu", seed=seed)
    phase0 = (np.arange(num_envs) * cyc["length"]) // num_envs
    start_from_cycle(env, cyc["states"][phase0])
    return env, case, Replay(cyc, mu, env, phase0)


def collect(speed: float, ds, encoder, decoders, args, gen) -> dict:
    """Observations and labels of the noisy open-loop replay at one speed (alive steps only)."""
    import torch

    from apt_warp.eval.rollout import hold_commands
    from apt_warp.layouts import ACTION

    env, case, replay = start_worlds("trot", speed, ds, encoder, decoders, args.num_envs, args.collect_s, args.seed)
    steps = int(round(args.collect_s / env.cfg.policy_dt_s))
    noisy = torch.zeros(ACTION.dim, dtype=torch.bool)
    noisy[ACTION["latent"]] = True
    noisy[ACTION["aux"]] = True
    alive = torch.ones(env.num_envs, dtype=torch.bool)
    rec: dict[str, list] = {"policy": [], "extero": [], "estimator_target": [], "label": [], "world": []}
    obs = env.get_observations()
    for t in range(steps):
        label = replay.action(t)
        executed = label + args.noise * torch.randn(label.shape, generator=gen) * noisy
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


def clone(data: dict, args) -> tuple:
    """Fit the default teacher actor to the labels; returns (actor, per-epoch losses)."""
    import torch
    import torch.nn.functional as F
    from tensordict import TensorDict

    from apt_warp.export.policy_io import build_actor
    from apt_warp.rl.config import teacher_config

    torch.manual_seed(args.seed)
    train_cfg = teacher_config("default").train_cfg()
    actor = build_actor(train_cfg)
    n = data["label"].shape[0]
    val = (data["world"] % 20) == 0  # about 5 % of the worlds held out
    idx_tr, idx_va = torch.nonzero(~val).view(-1), torch.nonzero(val).view(-1)

    def obs_of(idx):
        return TensorDict({"policy": data["policy"][idx], "extero": data["extero"][idx]}, batch_size=[len(idx)])

    actor.update_normalization(obs_of(idx_tr))  # the normalisers see the training rows once
    est_params = set(actor.estimator_parameters())
    opt = torch.optim.Adam([p for p in actor.parameters() if p not in est_params], lr=args.lr)
    opt_est = torch.optim.Adam(actor.estimator_parameters(), lr=args.lr)
    history = []
    for epoch in range(args.epochs):
        perm = idx_tr[torch.randperm(len(idx_tr))]
        tot, cnt = 0.0, 0
        for i in range(0, len(perm), args.batch):
            b = perm[i:i + args.batch]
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
        print(f"[bc] epoch {epoch + 1}/{args.epochs}: action MSE train {tot / cnt:.4f} val {v:.4f}", flush=True)
    return actor.eval(), train_cfg, history, n


def evaluate(speed: float, start: str, driver: str, actor, ds, encoder, decoders, args) -> dict:
    """One run of ``--eval-s``: ``driver`` 'bc' (the cloned actor) or 'replay' (open loop)."""
    import torch

    from apt_warp.eval.rollout import EvalCase, make_eval_env, rollout

    if start == "cycle":
        env, case, replay = start_worlds("trot", speed, ds, encoder, decoders, args.eval_envs, args.eval_s, args.seed + 1)
    else:
        case = EvalCase(vx_m_s=speed, tau_dec_scale=1.0)
        env = make_eval_env(case, decoders, num_envs=args.eval_envs, duration_s=args.eval_s, device="cpu",
                            seed=args.seed + 1)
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
    out = rollout(tally, policy, case, int(round(args.eval_s / env.cfg.policy_dt_s)))
    return {"speed_m_s": round(float(case.vx_m_s), 3), "start": start, "driver": driver,
            **rollout_row(env, tally, out)}


def save_policy(actor, train_cfg: dict, path: Path, meta: dict) -> None:
    """A teacher policy file (``POLICY_KEYS``): ``--task eval`` / ``--task export`` read it."""
    from apt_warp.files import save_atomic
    from apt_warp.rl.checkpoint import FORMAT, to_plain
    from apt_warp.rl.runner import layout_signature

    path.parent.mkdir(parents=True, exist_ok=True)
    save_atomic({"format": FORMAT, "iteration": 0, "actor_state_dict": actor.state_dict(),
                 "signature": layout_signature(0), "train_cfg": to_plain(train_cfg),
                 "teacher_cfg": to_plain(meta), "infos": {"made_by": "bench/bc_probe.py"}}, path)


COLUMNS = [("speed_m_s", "cmd m/s", ".2f"), ("start", "start", "s"), ("driver", "driver", "s"),
           ("survived", "alive", ".2f"), ("time_survived_s", "alive s", ".2f"), ("forward_speed_m_s", "fwd m/s", ".2f"),
           ("reward_per_s", "reward /s", ".3f"), ("lin_vel_tracking_per_s", "lin-vel /s", ".3f")]


def eval_rows(actor, args, ds, encoder, decoders, train_speeds) -> list[dict]:
    rows = []
    for speed in sorted(set(args.speeds) | set(args.eval_speeds)):
        for start, driver in (("cycle", "replay"), ("cycle", "bc"), ("stance", "bc")):
            rows.append(evaluate(speed, start, driver, actor, ds, encoder, decoders, args))
            rows[-1]["held_out"] = speed not in train_speeds
            print(rows[-1], flush=True)
    return rows


def evaluate_only(args, ds, encoder, decoders, artefact) -> int:
    from apt_warp.export.policy_io import load_actor

    export, info = load_actor(args.policy)

    def actor(obs):
        return export(obs["policy"], obs["extero"])

    rows = eval_rows(actor, args, ds, encoder, decoders, args.speeds)
    for r in rows:
        r["driver"] = "policy" if r["driver"] == "bc" else r["driver"]
    print_table(rows, COLUMNS)
    if args.out:
        write_json(Path(args.out), {"device": device_name("cpu"), "policy": args.policy, "policy_info": info,
                                    "decoders": str(artefact), "args": vars(args), "rows": rows})
    return 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", default=str(DEFAULT_DATASET))
    p.add_argument("--decoders", default=None, help="TVAE artefact (default: the shipped one)")
    p.add_argument("--speeds", type=float, nargs="+", default=[0.6, 0.8, 1.0, 1.2, 1.4], help="trot speeds [m/s]")
    p.add_argument("--eval-speeds", type=float, nargs="*", default=[0.9, 1.3], help="held-out speeds [m/s]")
    p.add_argument("--num-envs", type=int, default=32)
    p.add_argument("--collect-s", type=float, default=3.0)
    p.add_argument("--noise", type=float, default=0.2, help="std of the executed-action noise on latent and aux")
    p.add_argument("--epochs", type=int, default=40)
    p.add_argument("--batch", type=int, default=512)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--eval-envs", type=int, default=16)
    p.add_argument("--eval-s", type=float, default=5.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--save", default="artifacts/bc/bc_policy.pt")
    p.add_argument("--policy", default=None,
                   help="skip collecting and cloning: evaluate this policy file or checkpoint (e.g. a teacher run "
                        "started from the cloned actor with --init-policy)")
    p.add_argument("--out", default=None)
    args = p.parse_args()

    from apt_warp.warp_init import init_warp

    init_warp()
    import torch

    from apt_warp.tasks.teacher import SHIPPED_DECODERS
    from apt_warp.trajopt.io import load_motion_dataset
    from apt_warp.tvae.artifact import load_encoder
    from apt_warp.tvae.frozen import FrozenDecoders

    t0 = time.perf_counter()
    artefact = Path(args.decoders) if args.decoders else SHIPPED_DECODERS
    ds = load_motion_dataset(args.dataset)
    encoder = load_encoder(artefact)
    decoders = FrozenDecoders.from_artifact(artefact)
    if args.policy:
        return evaluate_only(args, ds, encoder, decoders, artefact)
    gen = torch.Generator().manual_seed(args.seed)
    parts, collected = [], []
    for speed in args.speeds:
        d = collect(speed, ds, encoder, decoders, args, gen)
        d["world"] = d["world"] + 1000 * len(parts)  # worlds of different speeds stay distinct in the split
        collected.append({"speed_m_s": speed, "samples": int(d["label"].shape[0]), "alive_share": d["alive_share"]})
        print(f"[bc] collected {collected[-1]}", flush=True)
        parts.append(d)
    data = {k: torch.cat([d[k] for d in parts]) for k in ("policy", "extero", "estimator_target", "label", "world")}
    collect_s = time.perf_counter() - t0
    actor, train_cfg, history, n = clone(data, args)
    clone_s = time.perf_counter() - t0 - collect_s
    rows = eval_rows(actor, args, ds, encoder, decoders, args.speeds)
    print(f"device: {device_name('cpu')}; {n} samples; collect {collect_s:.0f} s, clone {clone_s:.0f} s")
    print_table(rows, COLUMNS)
    root = Path(__file__).resolve().parents[1]
    shown = artefact.resolve().relative_to(root) if artefact.resolve().is_relative_to(root) else artefact
    save_policy(actor, train_cfg, Path(args.save), {"decoders": str(shown), "made_by": "bench/bc_probe.py"})
    out = Path(args.out) if args.out else RESULTS_DIR / f"bc_probe_{card_tag('cpu')}.json"
    write_json(out, {"device": device_name("cpu"), "decoders": str(shown), "dataset": args.dataset,
                     "args": {k: v for k, v in vars(args).items() if k not in ("out",)},
                     "collected": collected, "samples": n, "collect_s": collect_s, "clone_s": clone_s,
                     "history": history, "rows": rows, "policy_file": args.save})
    return 0


if __name__ == "__main__":
    sys.exit(main())
