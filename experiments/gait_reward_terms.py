"""Which reward terms pay a teacher more for the bound than for the trot, lane by lane?

    python -m experiments.gait_reward_terms --checkpoint P     # CPU: 7 lanes x 2 forced gaits, 16 robots x 10 s

Once S3's gait-diversity schedule has ended (``--schedule-iterations 12000`` from iteration 9892), the
campaign's teacher chose the bound at every 2 Hz switch on flat ground at 0-5 m/s, where its forced trot
tracks as well or better. This probe forces each gait on the same lanes and seeds and measures, in the
env's own reward code (:class:`apt_warp.eval.replay.RewardTally`), what PPO sees per second alive: the
composed reward, and every weighted S3 term before composition. The schedule coefficients are those of
``--iteration`` (default: the checkpoint's). ``delta_per_s`` is bound minus trot, so a positive value
is a term that favours the bound. Cases: flat ground at 1, 3 and 5 m/s; the level-6 hurdle, high-step
and gap lanes and the level-4 stairs at 2 m/s.

``--temperatures`` recomposes the same steps' terms under the 'exp' composition at other temperatures T
(``--exp-temperature`` of the teacher): ``return_by_temperature`` is each robot's sum over the rollout
(nothing after a fall), ``reward_per_s_by_temperature`` that sum per second alive. The last table says which gait
each T pays more, lane by lane. Under r_pos exp(r_neg / T) a penalty of 1 /s is worth about r_pos / T of
tracking at the margin (about 0.07 at T = 25, where tracking is about 1.9 /s), so the gait that tracks best
wins at large T, and the one with the smaller penalties where T is near r_pos, as under a plain sum.
``--scale TERM=K`` multiplies those weighted terms by K before the recomposition (the env's reward, and so
the rollout, stay as they are): what a re-weighted reward would pay the same steps. ``--save-steps S.npz``
keeps every step's weighted terms, so that ``experiments/gait_lever_grid.py`` can price a grid of scales and
temperatures without another rollout.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from apt_warp.layouts import GAITS
from bench.common import print_table, require_positive
from experiments import write_cpu_rows

ROOT = Path(__file__).resolve().parents[1]
LANES = ((None, None, 1.0), (None, None, 3.0), (None, None, 5.0), ("hurdle", 6, 2.0), ("high_step", 6, 2.0),
         ("gap", 6, 2.0), ("stairs", 4, 2.0))
COMPARED = GAITS[:2]  # trot and bound, the teacher's two decoders
COLUMNS = [("lane", "lane", "s"), ("gait", "gait", "s"), ("survived", "alive", ".2f"),
           ("forward_speed_m_s", "v [m/s]", ".2f"), ("reward_per_s", "reward/s", ".3f"),
           ("top_terms", "largest |bound - trot| terms per s", "s")]


def term_deltas(trot: dict, bound: dict, top: int | None = 4) -> dict:
    """Bound minus trot per weighted term per second alive, largest magnitude first: the ``top`` of them (None:
    all)."""
    keys = sorted(set(trot) | set(bound), key=lambda k: -abs(bound.get(k, 0.0) - trot.get(k, 0.0)))
    return {k: bound.get(k, 0.0) - trot.get(k, 0.0) for k in keys[:top]}


def run(lane, gait: str, decoders, ckpt: Path, args, kept: list | None = None) -> dict:
    from apt_warp.eval.replay import RewardTally
    from apt_warp.eval.rollout import EvalCase, rollout
    from apt_warp.rl.checkpoint import read_checkpoint
    from apt_warp.tasks.eval import case_env
    from kernels.rewards import REWARD_TERMS

    terrain, level, speed = lane
    case = EvalCase(vx_m_s=speed, tau_dec_scale=1.0, gait=gait, terrain=terrain, level=level)
    env, (policy, _info, _meta) = case_env(case, decoders, ckpt, num_envs=args.num_envs,
                                           duration_s=args.duration_s, device="cpu", seed=args.seed,
                                           tag="gait_reward_terms")
    iteration = args.iteration if args.iteration is not None else int(read_checkpoint(ckpt).get("iteration") or 0)
    env.set_training_iteration(iteration)
    tally = RewardTally(env, temperatures_per_s=tuple(args.temperatures), term_scales=args.term_scales,
                        keep_steps=kept is not None)
    out = rollout(tally, policy, case, int(round(args.duration_s / env.cfg.policy_dt_s)), seed=args.seed)
    alive_s = np.maximum(out["time_survived_s"], env.cfg.policy_dt_s)
    per_s = tally.terms.numpy() / alive_s[:, None]
    name = "flat" if terrain is None else f"{terrain} L{level}"
    if kept is not None:  # the steps that experiments/gait_lever_grid.py prices again
        kept.append({"steps": tally.steps().numpy().astype(np.float32), "alive_s": alive_s.astype(np.float32),
                     "composed": env.composed_terms.cpu().numpy().astype(np.float32),
                     "policy_dt_s": env.cfg.policy_dt_s})
    return {"lane": f"{name} {speed:g} m/s", "terrain": terrain, "level": level, "speed_m_s": speed, "gait": gait,
            "iteration": iteration, "survived": float(out["survived"].mean()),
            "forward_speed_m_s": float(np.mean(out["distance_m"] / alive_s)),
            "reward_per_s": float(np.mean(tally.ret.numpy() / alive_s)),
            "terms_per_s": {t: float(per_s[:, i].mean()) for i, (t, _w) in enumerate(REWARD_TERMS)}, "top_terms": "",
            "return_by_temperature": {f"{t:g}": float(tally.recomposed[:, j].mean())
                                      for j, t in enumerate(tally.temperatures_per_s)},
            "reward_per_s_by_temperature": {f"{t:g}": float((tally.recomposed[:, j].numpy() / alive_s).mean())
                                            for j, t in enumerate(tally.temperatures_per_s)}}


def preference_rows(rows: list[dict]) -> list[dict]:
    """Per lane, bound minus trot of the rollout's return at each recomposed temperature."""
    out = []
    for trot, bound in zip(rows[0::2], rows[1::2]):
        r = {"lane": trot["lane"]}
        for t, v in bound["return_by_temperature"].items():
            d = v - trot["return_by_temperature"][t]
            r[f"T{t}"] = f"{d:+.2f} {'bound' if d > 0 else 'trot'}"
        out.append(r)
    return out


def parse_term_values(p: argparse.ArgumentParser, items: list[str], many: bool = False) -> dict[str, list[float]]:
    """``--scale`` items TERM=K (``many``: TERM=K1,K2,...) as {term: [K, ...]}; ``p.error`` where TERM is no reward
    term or a K no number."""
    from kernels.rewards import TERM_INDEX

    out = {}
    for item in items:
        name, sep, values = item.partition("=")
        try:
            ks = [float(v) for v in values.split(",")]
        except ValueError:
            ks = []
        if not sep or not ks or (len(ks) > 1 and not many) or name not in TERM_INDEX:
            p.error(f"--scale {item!r}: want {'TERM=K1,K2,...' if many else 'TERM=K'} with TERM one of {list(TERM_INDEX)}")
        out[name] = ks
    return out


def parse_term_scales(p: argparse.ArgumentParser, items: list[str]) -> dict[str, float]:
    return {name: ks[0] for name, ks in parse_term_values(p, items).items()}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True, help="policy file or checkpoint")
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--duration-s", type=float, default=10.0)
    p.add_argument("--iteration", type=int, default=None,
                   help="training iteration of the gait-term schedules (default: the checkpoint's)")
    p.add_argument("--lanes", type=int, nargs="+", default=None, help="indices into LANES (default: all)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--temperatures", type=float, nargs="*", default=[25.0, 10.0, 5.0, 3.0, 2.0],
                   help="'exp' temperatures T [1/s] to recompose the recorded terms at (none: skip)")
    p.add_argument("--scale", nargs="*", default=[], metavar="TERM=K",
                   help="multiply these weighted terms by K before recomposing (the env's own reward is unchanged)")
    p.add_argument("--save-steps", default=None, metavar="NPZ",
                   help="also write every row's per-step weighted terms here (experiments/gait_lever_grid.py)")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    require_positive(p, num_envs=args.num_envs, duration_s=args.duration_s)
    args.term_scales = parse_term_scales(p, args.scale)
    if any(not t > 0 for t in args.temperatures):
        p.error(f"--temperatures must be > 0, got {args.temperatures}")
    lanes = LANES if args.lanes is None else [LANES[i] for i in args.lanes]

    from apt_warp.warp_init import init_warp

    init_warp()
    import torch

    from apt_warp.tasks.teacher import match_checkpoint_file_decoders
    from apt_warp.tvae.source import load_decoders

    torch.manual_seed(args.seed)
    ckpt = Path(args.checkpoint)
    source = argparse.Namespace(decoders=None, stub_decoders=False, seed=args.seed)
    match_checkpoint_file_decoders(source, ckpt)  # the decoders the teacher was trained with
    decoders = load_decoders(source, "cpu")
    rows, kept = [], ([] if args.save_steps else None)
    for lane in lanes:
        pair = {gait: run(lane, gait, decoders, ckpt, args, kept) for gait in COMPARED}
        deltas = term_deltas(pair["trot"]["terms_per_s"], pair["bound"]["terms_per_s"], top=None)
        pair["bound"]["delta_per_s"] = deltas
        pair["bound"]["top_terms"] = " ".join(f"{k} {v:+.3f}" for k, v in list(deltas.items())[:4])
        rows += [pair["trot"], pair["bound"]]
        print_table(rows[-2:], COLUMNS, flush=True)
    if args.temperatures:
        prefs = preference_rows(rows)
        print(f"bound - trot, {args.duration_s:g}-s return recomposed at T [1/s]:")
        print_table(prefs, [("lane", "lane", "s")] + [(k, k, "s") for k in prefs[0] if k != "lane"], flush=True)
    write_cpu_rows("gait_reward_terms", args, rows, COLUMNS, checkpoint=args.checkpoint)
    if kept is not None:
        save_steps(args.save_steps, rows, kept, args)
    return 0


def save_steps(path: str, rows: list[dict], kept: list[dict], args) -> None:
    """One npz: ``steps_<i>`` [S, N, K] and ``alive_s_<i>`` [N] of row i, the composed mask [K], the policy dt, the
    term names and the rows' lane, gait, iteration and checkpoint (``meta``, JSON)."""
    import json

    from kernels.rewards import REWARD_TERMS

    arrays = {}
    for i, k in enumerate(kept):
        arrays[f"steps_{i}"], arrays[f"alive_s_{i}"] = k["steps"], k["alive_s"]
    meta = {"checkpoint": args.checkpoint, "terms": [t for t, _w in REWARD_TERMS],
            "policy_dt_s": kept[0]["policy_dt_s"], "duration_s": args.duration_s, "seed": args.seed,
            "rows": [{k: r[k] for k in ("lane", "terrain", "level", "speed_m_s", "gait", "iteration", "survived",
                                       "forward_speed_m_s")} for r in rows]}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, composed=kept[0]["composed"], meta=np.array(json.dumps(meta)), **arrays)
    print(f"wrote {path} ({len(kept)} rows of steps)")


if __name__ == "__main__":
    sys.exit(main())
