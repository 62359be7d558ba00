"""Can the frozen decoders move the robot in the sim? Open-loop replay of one dataset gait cycle.

    python -m experiments.decoder_probe --cycle-start          # CPU, 16 flat worlds, 3 s per mode

For each gait (trot at --trot-speed, bound at --bound-speed) the dataset trajectory of that gait whose
speed is nearest is encoded window by window with the TVAE encoder (z = mu of frames t, t+1, t+2,
the decoders' training input), and the cycle of latents is played back open loop at the policy rate,
with the gait selected by a saturated gait logit and the command set to the trajectory's speed. Modes:

- ``zero``: latent 0 and aux 0 (PD to the default pose plus the decoders' torque for z = 0);
- ``latent``: the cycle's latents, aux 0 (the PD pulls the legs back to the default pose);
- ``latent+aux``: the latents, and aux that moves the PD target onto the cycle's joint angles;
- ``aux``: the same aux with tau_dec scaled to 0 (PD tracking of the cycle alone).

Each mode starts from the env's reset (the default stance at rest); ``--cycle-start`` adds the two aux
modes started instead from the cycle's first frame (joint angles and rates, body height, pitch and
body velocities of the dataset), so that no transient from standing precedes the replay.

Per mode: the share of worlds that did not terminate, the forward speed (distance along the command
over the time survived), and the env's reward and linear-velocity-tracking term per second. This
shows whether the APT action space can produce the dataset's motion at all, and what a policy that
found it would be paid beside one that stands.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from apt_warp.eval.replay import RewardTally, cycle_aux, cycle_of, encode_cycle, rollout_row, start_from_cycle
from apt_warp.trajopt.io import DEFAULT_PATH as DEFAULT_DATASET
from bench.common import card_tag, device_name, print_table, write_json
from experiments import RESULTS_DIR

MODES = ("zero", "latent", "latent+aux", "aux")


def physics_rate_config(decimation: int):
    """Today's env config with the physics at ``decimation`` substeps per 100 Hz policy step (4: 400 Hz, the
    default; 2: 200 Hz, issue 34's lever)."""
    from dataclasses import replace

    from apt_warp.env import EnvConfig

    cfg = EnvConfig()
    policy_dt_s = cfg.sim.physics_dt_s * cfg.sim.decimation
    return replace(cfg, sim=replace(cfg.sim, physics_dt_s=policy_dt_s / decimation, decimation=decimation))


def run_mode(mode: str, gait: str, cyc: dict, mu: np.ndarray, decoders, args, cycle_start: bool = False) -> dict:
    import torch

    from apt_warp.eval.rollout import EvalCase, make_eval_env, rollout
    from apt_warp.layouts import ACTION

    case = EvalCase(vx_m_s=cyc["speed"], tau_dec_scale=0.0 if mode == "aux" else 1.0)
    env = make_eval_env(case, decoders, num_envs=args.num_envs, duration_s=args.duration_s, device="cpu",
                        seed=args.seed, trained=physics_rate_config(args.decimation))
    aux = cycle_aux(cyc, env)
    n = cyc["length"]
    logit = 8.0 if gait == "bound" else -8.0
    t = [0]

    def policy(_obs):
        a = torch.zeros(env.num_envs, ACTION.dim)
        k = t[0] % n
        if mode in ("latent", "latent+aux"):
            a[:, ACTION["latent"]] = torch.as_tensor(mu[k])
        if mode in ("latent+aux", "aux"):
            a[:, ACTION["aux"]] = torch.as_tensor(aux[k], dtype=torch.float32)
        a[:, ACTION["gait_logit"]] = logit
        t[0] += 1
        return a

    if cycle_start:
        start_from_cycle(env, cyc["states"][0])
    tally = RewardTally(env)
    steps = int(round(args.duration_s / env.cfg.policy_dt_s))
    out = rollout(tally, policy, case, steps)
    return {"gait": gait, "mode": mode, "start": "cycle" if cycle_start else "stance", "command_m_s": cyc["speed"],
            **rollout_row(env, tally, out), "tau_dec_abs_Nm": float(out["tau_dec_abs_Nm"].mean())}


COLUMNS = [("gait", "gait", "s"), ("mode", "mode", "s"), ("start", "start", "s"), ("command_m_s", "cmd m/s", ".2f"),
           ("survived", "survived", ".2f"), ("time_survived_s", "alive s", ".2f"),
           ("forward_speed_m_s", "fwd m/s", ".2f"), ("reward_per_s", "reward /s", ".3f"),
           ("lin_vel_tracking_per_s", "lin-vel /s", ".3f"), ("tau_dec_abs_Nm", "|tau_dec| Nm", ".1f")]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", default=str(DEFAULT_DATASET))
    p.add_argument("--decoders", default=None, help="TVAE artefact (default: the shipped one)")
    p.add_argument("--trot-speed", type=float, default=1.0, help="[m/s]")
    p.add_argument("--bound-speed", type=float, default=3.0, help="[m/s]")
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--duration-s", type=float, default=3.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--modes", nargs="*", default=list(MODES), choices=MODES)
    p.add_argument("--cycle-start", action="store_true",
                   help="also run the aux modes from the cycle's first frame instead of the default stance")
    p.add_argument("--decimation", type=int, default=4,
                   help="physics substeps per 100 Hz policy step (4: 400 Hz physics, the default; 2: 200 Hz)")
    p.add_argument("--out", default=None)
    args = p.parse_args()

    from apt_warp.warp_init import init_warp

    init_warp()
    import torch

    from apt_warp.layouts import GAIT_ID
    from apt_warp.tvae.source import SHIPPED_DECODERS
    from apt_warp.trajopt.io import load_motion_dataset
    from apt_warp.tvae.artifact import load_encoder
    from apt_warp.tvae.frozen import FrozenDecoders

    artefact = Path(args.decoders) if args.decoders else SHIPPED_DECODERS
    ds = load_motion_dataset(args.dataset)
    encoder = load_encoder(artefact)
    decoders = FrozenDecoders.from_artifact(artefact)
    rows, cycles = [], {}
    for gait, speed in (("trot", args.trot_speed), ("bound", args.bound_speed)):
        cyc = cycle_of(ds, gait, speed)
        mu, rmse = encode_cycle(encoder, decoders, cyc, gait)
        with torch.no_grad():  # what the untrained head's mean latent decodes to
            tau0 = decoders(torch.zeros(1, mu.shape[1]), torch.full((1,), GAIT_ID[gait], dtype=torch.long))[0]
        cycles[gait] = {"speed_m_s": cyc["speed"], "length_steps": cyc["length"], "decoder_rmse_on_cycle_Nm": rmse,
                        "tau_dec_at_zero_latent_Nm": [round(float(v), 3) for v in tau0]}
        runs = [(mode, False) for mode in args.modes]
        if args.cycle_start:
            runs += [(mode, True) for mode in ("latent+aux", "aux") if mode in args.modes]
        for mode, cycle_start in runs:
            rows.append(run_mode(mode, gait, cyc, mu, decoders, args, cycle_start))
            print(rows[-1], flush=True)
    print(f"device: {device_name('cpu')}; physics {args.decimation} substeps per policy step; {args.num_envs} flat worlds, {args.duration_s} s per mode; cycles: {cycles}")
    print_table(rows, COLUMNS)
    out = Path(args.out) if args.out else RESULTS_DIR / f"decoder_probe_{card_tag('cpu')}.json"
    root = Path(__file__).resolve().parents[1]
    shown = artefact.resolve().relative_to(root) if artefact.resolve().is_relative_to(root) else artefact
    write_json(out, {"device": device_name("cpu"), "decoders": str(shown), "dataset": args.dataset,
                     "physics_rate_hz": 1.0 / physics_rate_config(args.decimation).sim.physics_dt_s,
                     "num_envs": args.num_envs, "duration_s": args.duration_s, "seed": args.seed,
                     "cycles": cycles, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
