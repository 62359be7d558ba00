"""A training run's summary (``training_summary.json``): throughput and what the policy does.

The logger feeds :meth:`TrainingSummary.record` once per iteration with the iteration's timings and
the means of the env's ``extras["log"]`` scalars; :meth:`TrainingSummary.to_dict` reduces them to
the numbers a closing note or ``bench/results/teacher_<card>.json`` quotes: samples, wall time,
samples/s end to end beside the collection-only rate (env stepping + policy inference) of the same
run, and the last iterations' means of velocity tracking, terrain level, gait and decoder share.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from apt_warp.device_info import device_name
from kernels.terminations import CLEARANCE_END_KEYS, CLEARANCE_ENDS, EPISODE_END_KEYS, EPISODE_ENDS
from terrains.curriculum import LEVEL_BY_TYPE_PREFIX, LEVEL_SHARE_PREFIX

# env log keys quoted in the summary (apt_warp/env/env_log.py: LogMixin._log) -> summary names
QUOTED_KEYS = {
    # weighted reward per second of episode; divided by the S3 weight (1.5, 0.5) it is the mean of the
    # exp(-error) kernel, 1 for perfect tracking
    "Episode_Reward/lin_vel_tracking": "rew_lin_vel_tracking_per_s",
    "Episode_Reward/ang_vel_tracking": "rew_ang_vel_tracking_per_s",
    "Curriculum/terrain_mean_level": "terrain_mean_level",
    "Curriculum/promoted_share": "terrain_promoted_share",
    "Curriculum/demoted_share": "terrain_demoted_share",
    "Curriculum/command_vx_max_m_s": "command_vx_max_m_s",
    "Gait/bound_fraction": "bound_fraction",
    "Torque/decoder_share": "decoder_torque_share",
    "Env/terminated_fraction": "terminated_fraction",
    "Env/solver_overflow_fraction": "solver_overflow_fraction",
    "Env/nonfinite_resets_total": "nonfinite_resets_total",
    **{key: f"end_{name}" for key, name in zip(EPISODE_END_KEYS, EPISODE_ENDS)},  # why episodes end (shares)
    **{key: f"end_{name}" for key, name in zip(CLEARANCE_END_KEYS, CLEARANCE_ENDS)},  # leg collisions by part
}


def quoted_name(key: str) -> str | None:
    """The summary name of an env log key, or None where the summary does not quote it (the curriculum's
    spread: terrain_level_<type>, terrain_level_share_<k>)."""
    if key in QUOTED_KEYS:
        return QUOTED_KEYS[key]
    for prefix, name in ((LEVEL_BY_TYPE_PREFIX, "terrain_level_"), (LEVEL_SHARE_PREFIX, "terrain_level_share_")):
        if key.startswith(prefix):
            return name + key[len(prefix):]
    return None


@dataclass
class TrainingSummary:
    """Per-iteration records of one process's training (rank 0 under torchrun)."""

    samples_per_iteration: int
    """num_steps_per_env * num_envs * world size."""
    window: int = 10
    """how many last iterations the quoted means average over."""
    iterations: list[dict] = field(default_factory=list)
    started_s: float = field(default_factory=time.perf_counter)

    def record(self, it: int, collect_s: float, learn_s: float, mean_reward: float | None,
               mean_episode_length: float | None, extras: dict[str, float], now_s: float | None = None) -> None:
        """One iteration's row, called once per iteration at the same point of the loop, so that the clock
        between two rows (``at_s``, seconds since the summary began) is one whole iteration: its collection
        and update, and the logging and checkpoint of the one before."""
        now = time.perf_counter() if now_s is None else now_s
        row = {"iteration": int(it), "collect_s": float(collect_s), "learn_s": float(learn_s),
               "at_s": float(now - self.started_s)}
        if mean_reward is not None:
            row["mean_reward"] = float(mean_reward)
        if mean_episode_length is not None:
            row["mean_episode_length"] = float(mean_episode_length)
        for key, value in extras.items():
            name = quoted_name(key)
            if name is not None:
                row[name] = float(value)
        self.iterations.append(row)

    def add_time(self, kind: str, seconds: float) -> None:
        """Add ``seconds`` spent outside the collection and update (``kind`` "log_s" or "save_s") to the
        last iteration's row."""
        if self.iterations:
            row = self.iterations[-1]
            row[kind] = row.get(kind, 0.0) + float(seconds)

    def to_dict(self, device: str, extra: dict | None = None) -> dict:
        rows = self.iterations
        collect = sum(r["collect_s"] for r in rows)
        learn = sum(r["learn_s"] for r in rows)
        n = len(rows)
        out = {
            "device": device_name(device),
            "iterations_this_run": n,
            "first_iteration": rows[0]["iteration"] if rows else None,
            "last_iteration": rows[-1]["iteration"] if rows else None,
            "samples_this_run": n * self.samples_per_iteration,
            "wall_time_s": time.perf_counter() - self.started_s,
            "collect_time_s": collect,
            "learn_time_s": learn,
            # end to end over the iterations (rollout + PPO update); collection alone = env + inference
            "samples_per_s_end_to_end": n * self.samples_per_iteration / max(collect + learn, 1e-9),
            "samples_per_s_collection": n * self.samples_per_iteration / max(collect, 1e-9),
        }
        # the first iteration pays kernel compilation and graph capture: quote the steady rate too
        if n > 1:
            steady = rows[1:]
            t = sum(r["collect_s"] + r["learn_s"] for r in steady)
            out["samples_per_s_end_to_end_after_first"] = len(steady) * self.samples_per_iteration / max(t, 1e-9)
            out.update(self._wall_rates(rows, t))
        last = rows[-self.window:]
        means = {}
        quoted = dict.fromkeys(k for r in last for k in r if k not in ("iteration", "collect_s", "learn_s"))
        for name in quoted:
            values = [r[name] for r in last if name in r]
            if values:
                means[name] = sum(values) / len(values)
        out[f"last_{len(last)}_iterations_mean"] = means
        out.update(extra or {})
        out["per_iteration"] = rows
        return out

    def _wall_rates(self, rows: list[dict], steady_s: float) -> dict:
        """The rate by the clock between the first and the last row, and what of that clock the collection
        and update do not account for: the logging, the checkpoints and GPU work that ran past the timers
        (their clock stops without a device synchronisation). Empty for rows without ``at_s``."""
        if any("at_s" not in r for r in (rows[0], rows[-1])):
            return {}
        wall = rows[-1]["at_s"] - rows[0]["at_s"]
        steps = len(rows) - 1
        logged = sum(r.get("log_s", 0.0) for r in rows[:-1])
        saved = sum(r.get("save_s", 0.0) for r in rows[:-1])
        return {"samples_per_s_wall": steps * self.samples_per_iteration / max(wall, 1e-9),
                "wall_s_per_iteration": wall / steps,
                "outside_loop_timers_s_per_iteration": (wall - steady_s) / steps,
                "log_s_per_iteration": logged / steps, "save_s_per_iteration": saved / steps,
                "saves": sum(1 for r in rows[:-1] if "save_s" in r)}
