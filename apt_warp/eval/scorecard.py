"""The scorecard: one fixed set of evaluation cases, scored the same way every time (issue 33).

:class:`ScorecardConfig` is the one home of the case list: flat ground at 0-5 m/s, the roughest
noise (level 10, +-6 cm) at 1 and 2 m/s, the 7 obstacle types at levels 2-10 at 2 m/s, and auto vs
forced trot vs forced bound on flat ground, all at the eval friction 0.85 and full decoder torque.
The full card is 300 agents x 10 s per case (the paper's count, for the GPU); :meth:`ScorecardConfig.quick`
derives the 2-core CPU card from it. ``train.py --task scorecard`` (:mod:`apt_warp.tasks.scorecard`)
runs the cases through ``--task eval``'s machinery; this module turns the runs into the card's
numbers (:func:`score_case`), its headline summary and the issue's milestone M1 (:func:`summarize`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from apt_warp.eval.metrics import nanmean
from apt_warp.eval.rollout import EvalCase

GROUPS = ("flat", "rough", "obstacle", "gait")
OBSTACLE_TYPES = ("stairs", "stepping_stones", "hurdle", "discrete", "high_step", "gap", "rough")
BOUND_LANES = ("high_step", "hurdle", "gap")  # Fig. 6B: bounding is elevated on these
STAND_SPEED_M_S = 0.1  # M1: |v| below this at a zero command is standing
# the iteration-1492 continuation's flat COT at 1-5 m/s was 0.21-0.25 (issue 33): "the flat trot keeps its COT"
FLAT_COT_MAX = 0.25


@dataclass(frozen=True)
class CardCase:
    """One case of the card: its group (one of :data:`GROUPS`) and the eval run it is."""

    group: str
    case: EvalCase

    @property
    def name(self) -> str:
        c = self.case
        where = "" if c.terrain is None else f" {c.terrain} L{c.level}"
        gait = f" {c.gait}" if self.group == "gait" or c.gait != "auto" else ""
        return f"{self.group}{where} vx {c.vx_m_s:g}{gait}"


@dataclass(frozen=True)
class ScorecardConfig:
    """The fixed card (issue 33, "What must exist" 1). Speeds [m/s], levels are the paper's 1..10."""

    flat_speeds_m_s: tuple[float, ...] = (0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0)
    rough_level: int = 10  # the rough lanes' noise at level 10 is +-6 cm
    rough_speeds_m_s: tuple[float, ...] = (1.0, 2.0)
    obstacle_types: tuple[str, ...] = OBSTACLE_TYPES
    obstacle_levels: tuple[int, ...] = (2, 4, 6, 8, 10)
    obstacle_speed_m_s: float = 2.0
    gait_modes: tuple[str, ...] = ("auto", "trot", "bound")
    gait_speeds_m_s: tuple[float, ...] = (1.0, 3.0, 5.0)
    success_distance_share: float = 0.8  # success: alive at the end and past 80 % of the commanded distance
    friction: float = 0.85  # EnvConfig.eval_friction (paper: friction 0.85 at evaluation); checked on the env
    tau_dec_scale: float = 1.0
    num_envs: int = 300  # paper: 300 agents per case (Fig. S9)
    duration_s: float = 10.0  # paper: 10 s episodes (Fig. 3C)
    quick: bool = False
    # the runs share envs (rollout.CaseBatch: the flat-plane cases in one, the 2 m/s lanes in another): three envs
    # instead of 49 on the full card. The quick card keeps one env per run, as its committed history was made.
    batched: bool = True

    def __post_init__(self) -> None:
        unknown = set(self.obstacle_types) - set(OBSTACLE_TYPES)
        if unknown:
            raise ValueError(f"obstacle types must be among {OBSTACLE_TYPES}, got {sorted(unknown)}")
        if any(v < 0 for v in self.flat_speeds_m_s) or self.obstacle_speed_m_s <= 0:
            raise ValueError("speeds must be >= 0 (flat) and > 0 (terrain lanes)")
        if not (self.num_envs > 0 and self.duration_s > 0):
            raise ValueError(f"num_envs and duration_s must be positive, got {self.num_envs}, {self.duration_s}")

    def quick_card(self) -> ScorecardConfig:
        """The 2-core CPU card: 8 agents x 5 s, obstacle levels 2 / 6 / 10, no 0.5 m/s flat case, gait modes
        at 1 and 5 m/s; every other case as in the full card. (8 x 6 s with the 3 m/s gait cases took
        10.7 min on the shared 2-core CPU.)"""
        return replace(self, flat_speeds_m_s=tuple(v for v in self.flat_speeds_m_s if v != 0.5),
                       obstacle_levels=tuple(lv for lv in self.obstacle_levels if lv in (2, 6, 10)),
                       gait_speeds_m_s=tuple(v for v in self.gait_speeds_m_s if v != 3.0),
                       num_envs=8, duration_s=5.0, quick=True, batched=False)

    def cases(self) -> list[CardCase]:
        """Every case in card order: flat, rough, obstacle lanes (type-major), gait modes (speed-major)."""
        s = self.tau_dec_scale
        out = [CardCase("flat", EvalCase(v, s)) for v in self.flat_speeds_m_s]
        out += [CardCase("rough", EvalCase(v, s, terrain="rough", level=self.rough_level))
                for v in self.rough_speeds_m_s]
        out += [CardCase("obstacle", EvalCase(self.obstacle_speed_m_s, s, terrain=t, level=lv))
                for t in self.obstacle_types for lv in self.obstacle_levels]
        out += [CardCase("gait", EvalCase(v, s, gait=g)) for v in self.gait_speeds_m_s for g in self.gait_modes]
        return out


def distinct_runs(cases: list[CardCase]) -> list[EvalCase]:
    """The eval runs the card needs, each once (rough level 10 at 2 m/s is also an obstacle case, and the
    auto gait cases are flat cases), in card order."""
    return list(dict.fromkeys(c.case for c in cases))


def _ratio(num, den):
    return None if num is None or den is None or not den or not math.isfinite(num) else num / den


def distance_success(run: dict, speed_m_s: float, success_distance_share: float, policy_dt_s: float) -> tuple[float, float]:
    """(success, commanded distance [m]) of one eval run with ``agents``: the share of agents alive at the end
    and at least ``success_distance_share`` of ``|v_cmd| x num_steps x policy_dt_s`` along the command (at a
    zero command alive alone)."""
    a = run["agents"]
    commanded_m = speed_m_s * run["num_steps"] * policy_dt_s
    reached = np.asarray(a["distance_m"]) >= success_distance_share * commanded_m if commanded_m > 0 else True
    return float(np.mean(np.asarray(a["survived"]).astype(bool) & reached)), commanded_m


def score_case(card_case: CardCase, run: dict, success_distance_share: float, policy_dt_s: float) -> dict:
    """The card's numbers of one case from its eval run (:func:`apt_warp.tasks.eval.run_case`'s dict,
    with ``agents``): the eval's numbers plus ``alive_share``, ``success`` (alive at the end and at
    least ``success_distance_share`` of the commanded distance ``|v_cmd| x num_steps x policy_dt_s`` along the
    command; at a zero command alive alone), ``speed_ratio`` (mean speed / command; ``None`` at a zero command) and
    ``abs_speed_m_s`` (mean over agents of |horizontal displacement| / survived time: the stand test)."""
    c, a = card_case.case, {k: np.asarray(v) for k, v in run["agents"].items()}
    success, commanded_m = distance_success(run, c.speed_m_s, success_distance_share, policy_dt_s)
    t = a["time_survived_s"]
    with np.errstate(divide="ignore", invalid="ignore"):
        abs_speed = np.where(t > 0, a["displacement_m"] / t, np.nan)
    numbers = {k: v for k, v in run.items() if k not in ("agents",)}
    return {
        "name": card_case.name, "group": card_case.group, **numbers,
        "alive_share": run["success_rate"],
        "success": success,
        "commanded_distance_m": commanded_m,
        "speed_ratio": _ratio(run["mean_speed_m_s"], c.speed_m_s),
        "abs_speed_m_s": nanmean(abs_speed),
        "agents": run["agents"],
    }


def _pick(cases: list[dict], key: str, reduce, **where) -> float | None:
    """``reduce`` of ``key`` over the cases matching ``where`` (a value, or a callable on the value);
    ``None`` when none match or none is defined."""
    def ok(case):
        return all(f(case.get(k)) if callable(f) else case.get(k) == f for k, f in where.items())

    values = [c[key] for c in cases if ok(c) and c.get(key) is not None and math.isfinite(c[key])]
    return float(reduce(values)) if values else None


def _criterion(value, threshold: float, op: str, what: str) -> dict:
    passed = None if value is None else (value >= threshold if op == ">=" else value < threshold if op == "<"
                                         else value <= threshold)
    return {"value": value, "threshold": threshold, "op": op, "pass": passed, "what": what}


def summarize(cases: list[dict], iteration: int | None, success_distance_share: float = 0.8) -> tuple[dict, dict]:
    """(summary, m1) of the scored cases. ``summary``: the headline numbers and ``line``, the one-line
    summary; ``m1``: the issue's milestone M1, criterion -> value, threshold, op, pass (``None`` when the
    card has no case for it)."""
    flat = dict(group="flat", gait="auto")
    in_1_5, in_1_4 = (lambda v: 1.0 <= v <= 5.0), (lambda v: 1.0 <= v <= 4.0)
    obstacle = dict(group="obstacle")
    s = {
        "flat_alive_min_1_5": _pick(cases, "alive_share", min, **flat, speed_m_s=in_1_5),
        "flat_speed_ratio_min_1_4": _pick(cases, "speed_ratio", min, **flat, speed_m_s=in_1_4),
        "flat_speed_ratio_mean_1_4": _pick(cases, "speed_ratio", np.mean, **flat, speed_m_s=in_1_4),
        "flat_cot_max_1_5": _pick(cases, "cot_mech", max, **flat, speed_m_s=in_1_5),
        "stand_abs_speed_m_s": _pick(cases, "abs_speed_m_s", max, **flat, speed_m_s=0.0),
        "rough_alive_min": _pick(cases, "alive_share", min, group="rough"),
        "rough_speed_ratio_min": _pick(cases, "speed_ratio", min, group="rough"),
        "obstacle_success_L2_6": _pick(cases, "success", np.mean, **obstacle, level=lambda lv: 2 <= lv <= 6),
        "obstacle_success_L8_10": _pick(cases, "success", np.mean, **obstacle, level=lambda lv: 8 <= lv <= 10),
        "bound_fraction_high_step_hurdle_gap_L6plus": _pick(
            cases, "bound_fraction", np.mean, **obstacle, terrain_type=lambda t: t in BOUND_LANES,
            level=lambda lv: lv >= 6),
        "bound_fraction_flat_auto_max": _pick(cases, "bound_fraction", max, **flat),
        # a schedule, not a choice by the state, changes the gait at many instants of a steady flat run
        "gait_changes_per_switch_flat_auto_mean": _pick(cases, "gait_changes_per_switch", np.mean, **flat,
                                                        speed_m_s=in_1_5),
        **{f"gait_{g}_alive_min": _pick(cases, "alive_share", min, group="gait", gait=g) for g in ("auto", "trot", "bound")},
        **{f"gait_{g}_speed_ratio_mean": _pick(cases, "speed_ratio", np.mean, group="gait", gait=g)
           for g in ("auto", "trot", "bound")},
    }
    pct = f"{success_distance_share:.0%}"
    m1 = {
        "flat_alive_1_5": _criterion(s["flat_alive_min_1_5"], 1.0, ">=", "every robot alive on flat ground at 1-5 m/s"),
        "flat_speed_ratio_1_4": _criterion(s["flat_speed_ratio_min_1_4"], 0.8, ">=",
                                           "speed at least 80 % of the command at each of 1-4 m/s"),
        "rough_alive_1_2": _criterion(s["rough_alive_min"], 1.0, ">=",
                                      "every robot alive on +-6 cm noise (rough level 10) at 1-2 m/s"),
        "stand": _criterion(s["stand_abs_speed_m_s"], STAND_SPEED_M_S, "<", "|v| < 0.1 m/s at a 0 m/s command"),
        "obstacle_success_L2_6": _criterion(s["obstacle_success_L2_6"], 0.7, ">=",
                                            f"success (alive, {pct} of the distance) over the 7 types at levels "
                                            f"2-6, 2 m/s"),
        "bound_high_step_hurdle_gap_L6plus": _criterion(s["bound_fraction_high_step_hurdle_gap_L6plus"], 0.3, ">=",
                                                        "bound fraction on high-step, hurdle, gap lanes, level >= 6"),
        "flat_cot_1_5": _criterion(s["flat_cot_max_1_5"], FLAT_COT_MAX, "<=",
                                   "the flat trot keeps its COT (the iteration-1492 continuation: 0.21-0.25)"),
    }
    measured = [c for c in m1.values() if c["pass"] is not None]

    def f(x, spec=".2f"):
        return "n/a" if x is None else format(x, spec)

    it = "?" if iteration is None else iteration
    s["m1_passed"], s["m1_measured"] = sum(c["pass"] for c in measured), len(measured)
    s["line"] = (f"scorecard it={it}: flat alive {f(s['flat_alive_min_1_5'])} speed/cmd "
                 f"{f(s['flat_speed_ratio_min_1_4'])} min (1-4 m/s), COT {f(s['flat_cot_max_1_5'])} max, "
                 f"rough alive {f(s['rough_alive_min'])}, obstacles success {f(s['obstacle_success_L2_6'])} (L2-6) "
                 f"{f(s['obstacle_success_L8_10'])} (L8-10), stand |v| {f(s['stand_abs_speed_m_s'])}, bound frac "
                 f"high-step/hurdle/gap L6+ {f(s['bound_fraction_high_step_hurdle_gap_L6plus'])}; "
                 f"M1 {s['m1_passed']}/{len(m1)} pass" + ("" if len(measured) == len(m1)
                                                         else f" ({len(m1) - len(measured)} not measured)"))
    return s, m1
