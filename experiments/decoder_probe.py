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

from apt_warp.trajopt.io import DEFAULT_PATH as DEFAULT_DATASET
from bench.common import card_tag, device_name, print_table, write_json
from experiments import RESULTS_DIR

MODES = ("zero", "latent", "latent+aux", "aux")


class RewardTally:
    """The env seen by :func:`apt_warp.eval.rollout.rollout`, summing each world's reward and
    weighted S3 terms (``terms`` [N, K], order of ``REWARD_TERMS``, per policy step as the env adds
    them) while it is alive (the rollout freezes a world at its first done)."""

    def __init__(self, env):
        import torch

        from kernels.rewards import NUM_REWARD_TERMS

        self._env = env
        self.alive = torch.ones(env.num_envs, dtype=torch.bool, device=env.device)
        self.reward = torch.zeros(env.num_envs, device=env.device)
        self.terms = torch.zeros(env.num_envs, NUM_REWARD_TERMS, device=env.device)

    def __getattr__(self, name):
        return getattr(self._env, name)

    @property
    def lin_vel(self):
        from kernels.rewards import TERM_INDEX

        return self.terms[:, TERM_INDEX["lin_vel_tracking"]]

    def step(self, actions):
        env = self._env
        before = env.b.episode_sums.clone()
        obs, rew, done, extras = env.step(actions)
        # a done world's sums were reset in step(): its last terms are lost, and it is frozen anyway
        ok = (self.alive & ~done).float()
        self.terms += (env.b.episode_sums - before) * ok.view(-1, 1)
        self.reward += rew * ok
        self.alive &= ~done
        return obs, rew, done, extras


def cycle_of(ds, gait: str, speed: float) -> dict:
    """The trajectory of ``gait`` nearest to ``speed``: raw states [L, 69], torques [L, 12], speed."""
    from apt_warp.layouts import GAIT_ID

    idx = np.nonzero(ds.gait == GAIT_ID[gait])[0]
    i = idx[np.argmin(np.abs(ds.speed[idx] - speed))]
    s, n = int(ds.start[i]), int(ds.length[i])
    return {"states": ds.states[s:s + n], "torques": ds.torques[s:s + n], "speed": float(ds.speed[i]), "length": n}


def encode_cycle(encoder, decoders, cyc: dict, gait: str) -> tuple[np.ndarray, float]:
    """mu of every (wrapped) 3-frame window of the cycle [L, 16], and the decoders' torque RMSE on it [N m]."""
    import torch

    from apt_warp.layouts import GAIT_ID

    n = cyc["length"]
    rows = (np.arange(n)[:, None] + np.arange(3)[None, :]) % n
    with torch.no_grad():
        mu, _ = encoder(torch.as_tensor(cyc["states"][rows]))
        tau = decoders(mu, torch.full((n,), GAIT_ID[gait], dtype=torch.long))
    rmse = float(torch.sqrt(((tau - torch.as_tensor(cyc["torques"])) ** 2).mean()))
    return mu.numpy(), rmse


def start_from_cycle(env, frame: np.ndarray) -> None:
    """Put the worlds in the state of dataset frames (69-d, MOTION_STATE; one frame [69] for all worlds or
    one per world [N, 69]), as the env's reference-frame reset does: body height above the flat eval
    ground (z = 0), pitch from the projected gravity, roll and yaw 0, body-frame velocities rotated to
    the world, joint angles and rates."""
    import torch

    from apt_warp.env.reference import ReferenceFrames

    n = env.num_envs
    frames = np.broadcast_to(np.asarray(frame, dtype=np.float32), (n, frame.shape[-1]))
    ref = ReferenceFrames.from_states(frames, np.zeros(n))
    origins = env.sim.joint_q[:, :3].clone()
    origins[:, 2] = 0.0
    q, qd = ref.sim_state(torch.arange(n), torch.zeros(n), origins)
    env.sim.reset_worlds(torch.ones(n, dtype=torch.bool, device=env.device), q, qd)


def cycle_aux(cyc: dict, env) -> np.ndarray:
    """The aux action [L, 12] that moves the PD target onto the cycle's joint angles."""
    from apt_warp.layouts import MOTION_STATE

    q_ref = cyc["states"][:, MOTION_STATE["joint_pos"]]
    return (q_ref - env.sim.spec.q_default_rad[None, :]) / env.sim.cfg.a_scale_rad


def physics_rate_config(decimation: int):
    """Today's env config with the physics at ``decimation`` substeps per 100 Hz policy step (4: 400 Hz, the
    default; 2: 200 Hz, issue 34's lever)."""
    from dataclasses import replace

    from apt_warp.env import EnvConfig

    cfg = EnvConfig()
    policy_dt_s = cfg.sim.physics_dt_s * cfg.sim.decimation
    return replace(cfg, sim=replace(cfg.sim, physics_dt_s=policy_dt_s / decimation, decimation=decimation))


def rollout_row(env, tally, out: dict) -> dict:
    """Share alive, time alive, forward speed, reward and linear-velocity tracking per second of a rollout."""
    alive_s = np.maximum(out["time_survived_s"], env.cfg.policy_dt_s)
    return {"survived": float(out["survived"].mean()), "time_survived_s": float(out["time_survived_s"].mean()),
            "forward_speed_m_s": float(np.mean(out["distance_m"] / alive_s)),
            "reward_per_s": float(np.mean(tally.reward.numpy() / alive_s)),
            "lin_vel_tracking_per_s": float(np.mean(tally.lin_vel.numpy() / alive_s))}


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
    from apt_warp.tasks.teacher import SHIPPED_DECODERS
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
