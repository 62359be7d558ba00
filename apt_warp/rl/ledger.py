"""The teacher ledger (``bench/results/teacher_ledger.jsonl``): one JSON line per training chunk of a
lineage, so that progress is comparable across chunks, resumes, warm starts and GPU lendings (issue 33).

A chunk is one ``--task teacher`` process; its training summary (:mod:`apt_warp.rl.summary`) gives
the iterations, samples, throughput and the last-window means. A warm start (``--warm-start`` from a
policy file) and a resume both continue the lineage's iteration count, so each line carries the
lineage's cumulative iterations (``last_iteration + 1``) and samples (the previous line's plus the
chunk's). A chunk must start where the previous line ends: for a chunk cut off past the checkpoint
the next one resumed from, write the cut chunk's line up to that checkpoint (``line_without_summary``).

``python -m apt_warp.rl.ledger append --summary S.json --card ... --start-policy P --flags "..."
[--scorecard scorecard.json]`` appends a chunk; ``python -m apt_warp.rl.ledger plot --out PNG`` plots
the lineage against cumulative samples.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from apt_warp.files import file_sha256

DEFAULT_LEDGER = Path("bench/results/teacher_ledger.jsonl")
HISTOGRAM_MISSING = ("not in the training summary: the env of that chunk logged only Curriculum/terrain_mean_level, "
                     "no histogram of levels and nothing per terrain type")
SHARE, BY_TYPE = "terrain_level_share_", "terrain_level_"  # summary names (apt_warp.rl.summary.quoted_name)


def level_spread(means: dict) -> tuple[dict | None, dict | None]:
    """(level index -> share, type -> mean level index) from a summary's window means, None where absent."""
    shares = {int(k[len(SHARE):]): v for k, v in means.items() if k.startswith(SHARE)}
    by_type = {k[len(BY_TYPE):]: v for k, v in means.items() if k.startswith(BY_TYPE) and not k.startswith(SHARE)}
    return (dict(sorted(shares.items())) or None), (by_type or None)


class LedgerError(ValueError):
    """A chunk the ledger refuses (a duplicate, overlapping or non-contiguous one) or an unreadable input."""


@dataclass
class LedgerLine:
    """One training chunk of a lineage. Rates [samples/s], times [s], tracking [reward/s] (S3 weights
    1.5 linear, 0.5 yaw: divided by them it is the mean exp(-error) kernel)."""

    lineage: str
    date_utc: str  # when the chunk ended (ISO 8601), or the day where the hour is unknown
    card: str  # the GPU model (or "cpu")
    start_policy: str | None  # what the chunk started from: a warm-start policy file, a resumed checkpoint
    start_policy_sha256: str | None
    flags: str
    first_iteration: int
    last_iteration: int
    iterations: int  # in this chunk
    samples: int  # in this chunk
    cumulative_iterations: int  # of the lineage, iterations 0..last_iteration
    cumulative_samples: int
    samples_per_iteration: int | None = None
    wall_time_s: float | None = None
    samples_per_s_end_to_end: float | None = None
    samples_per_s_collection: float | None = None
    samples_per_s_wall: float | None = None  # by the clock over the loop: logging and checkpoints included
    window_iterations: int | None = None  # the last-window means below average over this many iterations
    tracking_lin_per_s: float | None = None
    tracking_yaw_per_s: float | None = None
    terrain_mean_level: float | None = None  # level index, 0-1 flat, index k = paper level k - 1
    terrain_level_histogram: dict | None = None  # level index -> share of the envs there (last window)
    terrain_level_by_type: dict | None = None  # terrain type -> mean level index of its envs (last window)
    terrain_level_histogram_note: str | None = None
    command_vx_max_m_s: float | None = None
    bound_fraction: float | None = None
    decoder_torque_share: float | None = None
    termination_shares: dict = field(default_factory=dict)  # why episodes ended, share of the ended
    mean_reward: float | None = None
    mean_episode_length: float | None = None
    summary_file: str | None = None
    summary_sha256: str | None = None
    scorecard: dict | None = None  # the chunk's scorecard: file, policy sha256, summary (headline + line), M1 passes
    note: str | None = None
    branch_of: str | None = None  # the lineage this one forks from (its first line continues that lineage's count)

    @classmethod
    def from_dict(cls, d: dict) -> LedgerLine:
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


def sha256_file(path: str | Path) -> str | None:
    """sha256 of a file, or None where it does not exist (a ledger line may name a file of another machine)."""
    return file_sha256(path) if Path(path).is_file() else None


def read_ledger(path: str | Path = DEFAULT_LEDGER) -> list[LedgerLine]:
    """Every line of the ledger, in file order; a missing file is an empty ledger."""
    p = Path(path)
    if not p.is_file():
        return []
    out = []
    for k, text in enumerate(p.read_text().splitlines(), 1):
        if text.strip():
            try:
                out.append(LedgerLine.from_dict(json.loads(text)))
            except (json.JSONDecodeError, TypeError) as e:
                raise LedgerError(f"{p}:{k}: not a ledger line ({e})") from None
    return out


def last_of_lineage(lines: list[LedgerLine], lineage: str) -> LedgerLine | None:
    same = [ln for ln in lines if ln.lineage == lineage]
    return max(same, key=lambda ln: ln.last_iteration) if same else None


def lineage_chain(lines: list[LedgerLine], lineage: str) -> list[LedgerLine]:
    """The chunks a lineage's last policy was trained through, by iteration: its own lines and, for a
    branch, its parent's up to the branch point (recursively); a sibling branch's lines are not in it."""
    own = sorted((ln for ln in lines if ln.lineage == lineage), key=lambda ln: ln.first_iteration)
    if not own or not own[0].branch_of:
        return own
    first = own[0].first_iteration
    parent = [ln for ln in lineage_chain(lines, own[0].branch_of) if ln.last_iteration < first]
    return parent + own


def branch_point(lines: list[LedgerLine], parent: str, first_iteration: int) -> LedgerLine:
    """The line of lineage ``parent`` that a branch starting at ``first_iteration`` forks from: the one
    ending at ``first_iteration - 1`` (a branch warm-starts from that chunk's last policy)."""
    same = [ln for ln in lines if ln.lineage == parent]
    if not same:
        raise LedgerError(f"no lineage {parent!r} to branch from")
    for ln in same:
        if ln.last_iteration == first_iteration - 1:
            return ln
    ends = ", ".join(str(ln.last_iteration) for ln in same)
    raise LedgerError(f"a branch starting at iteration {first_iteration} forks from a chunk of {parent!r} ending at "
                      f"{first_iteration - 1}; its chunks end at {ends}")


def window_means(summary: dict) -> tuple[int | None, dict]:
    """(window length, means) of a summary's ``last_<n>_iterations_mean``."""
    for k, v in summary.items():
        m = re.fullmatch(r"last_(\d+)_iterations_mean", k)
        if m:
            return int(m.group(1)), v
    return None, {}


def scorecard_entry(path: str | Path) -> dict:
    """What a line keeps of a scorecard JSON (``train.py --task scorecard``)."""
    card = json.loads(Path(path).read_text())
    return {"file": str(path), "policy_sha256": card.get("policy_sha256"), "checkpoint": card.get("checkpoint"),
            "last_iteration": card.get("last_iteration"), "quick": card.get("config", {}).get("quick"),
            "num_envs": card.get("num_envs"), "duration_s": card.get("duration_s"), "device": card.get("device"),
            "summary": card["summary"], "m1": {k: v["pass"] for k, v in card.get("m1", {}).items()}}


def line_from_summary(summary: dict, previous: LedgerLine | None, *, lineage: str, card: str | None = None,
                      start_policy: str | None = None, flags: str = "", date_utc: str | None = None,
                      summary_file: str | None = None, scorecard: dict | None = None,
                      note: str | None = None, summary_sha256: str | None = None) -> LedgerLine:
    """A line from a training summary dict (:meth:`apt_warp.rl.summary.TrainingSummary.to_dict`) that
    continues ``previous`` (the lineage's last line; ``None`` for a chunk that starts the lineage at
    iteration 0)."""
    first, last = int(summary["first_iteration"]), int(summary["last_iteration"])
    samples = int(summary["samples_this_run"])
    iterations = int(summary.get("iterations_this_run", last - first + 1))
    if previous is None:
        if first != 0:
            raise LedgerError(f"the chunk starts at iteration {first}, but lineage {lineage!r} has no line yet: "
                              f"write the lineage's earlier chunks first (a warm start continues their count)")
        cumulative = samples
    else:
        if first != previous.last_iteration + 1:
            raise LedgerError(f"the chunk starts at iteration {first}, but lineage {lineage!r} ends at "
                              f"{previous.last_iteration}: a chunk continues the lineage at "
                              f"{previous.last_iteration + 1}")
        cumulative = previous.cumulative_samples + samples
    n, means = window_means(summary)
    hist, by_type = level_spread(means)
    ends = {k[len("end_"):]: v for k, v in means.items() if k.startswith("end_")}
    return LedgerLine(
        lineage=lineage, date_utc=date_utc or time.strftime("%Y-%m-%dT%H:%MZ", time.gmtime()),
        card=card or summary.get("device", "unknown"), start_policy=start_policy,
        start_policy_sha256=sha256_file(start_policy) if start_policy else None, flags=flags,
        first_iteration=first, last_iteration=last, iterations=iterations, samples=samples,
        cumulative_iterations=last + 1, cumulative_samples=cumulative,
        samples_per_iteration=samples // iterations if iterations else None,
        wall_time_s=summary.get("wall_time_s"), samples_per_s_end_to_end=summary.get("samples_per_s_end_to_end"),
        samples_per_s_collection=summary.get("samples_per_s_collection"),
        samples_per_s_wall=summary.get("samples_per_s_wall"), window_iterations=n,
        tracking_lin_per_s=means.get("rew_lin_vel_tracking_per_s"),
        tracking_yaw_per_s=means.get("rew_ang_vel_tracking_per_s"),
        terrain_mean_level=means.get("terrain_mean_level"), terrain_level_histogram=hist,
        terrain_level_by_type=by_type,
        terrain_level_histogram_note=None if hist else HISTOGRAM_MISSING,
        command_vx_max_m_s=means.get("command_vx_max_m_s"), bound_fraction=means.get("bound_fraction"),
        decoder_torque_share=means.get("decoder_torque_share"), termination_shares=ends,
        mean_reward=means.get("mean_reward"), mean_episode_length=means.get("mean_episode_length"),
        summary_file=summary_file,
        summary_sha256=summary_sha256 or (sha256_file(summary_file) if summary_file else None),
        scorecard=scorecard, note=note)


def line_without_summary(previous: LedgerLine | None, *, lineage: str, first_iteration: int, last_iteration: int,
                         samples_per_iteration: int, card: str, start_policy: str | None = None, flags: str = "",
                         date_utc: str, wall_time_s: float | None = None, note: str) -> LedgerLine:
    """A chunk that left no summary (cut off by its call's time limit): only its iterations are known."""
    n = last_iteration - first_iteration + 1
    summary = {"first_iteration": first_iteration, "last_iteration": last_iteration, "iterations_this_run": n,
               "samples_this_run": n * samples_per_iteration, "wall_time_s": wall_time_s}
    line = line_from_summary(summary, previous, lineage=lineage, card=card, start_policy=start_policy, flags=flags,
                             date_utc=date_utc, note=note)
    line.terrain_level_histogram_note = "no training summary"
    return line


def refuse_overlap(lines: list[LedgerLine], lineage: str, first: int, last: int, where: str | Path = "ledger") -> None:
    """Raise :class:`LedgerError` when iterations ``first..last`` overlap a line of ``lineage``."""
    for old in lines:
        if old.lineage == lineage and old.first_iteration <= last and first <= old.last_iteration:
            same = (old.first_iteration, old.last_iteration) == (first, last)
            raise LedgerError(f"{where}: {'duplicate chunk' if same else 'overlapping chunk'}: lineage {lineage!r} "
                              f"already has iterations {old.first_iteration}-{old.last_iteration} "
                              f"(this chunk: {first}-{last})")


def append_line(path: str | Path, line: LedgerLine) -> LedgerLine:
    """Append ``line`` to the ledger at ``path``, keeping every earlier line; refuse a chunk whose
    iterations overlap a line of its lineage already there (a duplicate, or a second record of a chunk)."""
    p = Path(path)
    lines = read_ledger(p)
    refuse_overlap(lines, line.lineage, line.first_iteration, line.last_iteration, p)
    for old in lines:
        if line.summary_sha256 and old.summary_sha256 == line.summary_sha256:
            raise LedgerError(f"{p}: duplicate chunk: the summary {line.summary_file} is already the line of "
                              f"iterations {old.first_iteration}-{old.last_iteration}")
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "a") as f:
        f.write(json.dumps(asdict(line)) + "\n")
    return line


def _continued(lines: list[LedgerLine], lineage: str | None, branch_of: str | None,
               first_iteration: int | None) -> tuple[str, LedgerLine | None]:
    """(lineage, the line a chunk starting at ``first_iteration`` continues): the lineage's last line, or
    for a branch's first chunk the parent's line it forks from. ``lineage`` defaults to the last line's."""
    if branch_of and (lineage is None or lineage == branch_of):
        raise LedgerError("--branch-of needs --lineage NAME, a new lineage apart from the parent")
    lineage = lineage or (lines[-1].lineage if lines else "teacher")
    previous = last_of_lineage(lines, lineage)
    if branch_of and previous is None:  # the branch's first chunk
        if first_iteration is None:
            raise LedgerError("without --summary, give --first-iteration")
        previous = branch_point(lines, branch_of, int(first_iteration))
    return lineage, previous


def append_chunk(path: str | Path, summary: dict, *, lineage: str | None = None, branch_of: str | None = None,
                 card: str | None = None, start_policy: str | None = None, flags: str = "",
                 date_utc: str | None = None, summary_file: str | None = None, scorecard: dict | None = None,
                 note: str | None = None, summary_sha256: str | None = None) -> LedgerLine:
    """Append the chunk of training summary ``summary`` to the ledger at ``path`` (``lineage``: default
    that of the last line; ``branch_of``: the lineage a new one forks from); returns its line."""
    lines = read_ledger(path)
    lineage, previous = _continued(lines, lineage, branch_of, summary["first_iteration"])
    refuse_overlap(lines, lineage, summary["first_iteration"], summary["last_iteration"], path)
    line = line_from_summary(summary, previous, lineage=lineage, card=card, start_policy=start_policy, flags=flags,
                             date_utc=date_utc, summary_file=summary_file, scorecard=scorecard, note=note,
                             summary_sha256=summary_sha256)
    if branch_of and previous.lineage != lineage:
        line.branch_of = branch_of
    return append_line(path, line)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m apt_warp.rl.ledger", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    a = sub.add_parser("append", help="append one training chunk")
    a.add_argument("--ledger", default=str(DEFAULT_LEDGER))
    a.add_argument("--summary", default=None, help="the chunk's training_summary.json")
    a.add_argument("--card", default=None, help="GPU model (default: the summary's device)")
    a.add_argument("--start-policy", default=None, help="the policy file or checkpoint the chunk started from")
    a.add_argument("--flags", default="", help="the --task teacher flags of the chunk")
    a.add_argument("--scorecard", default=None, help="the chunk's scorecard.json (train.py --task scorecard)")
    a.add_argument("--lineage", default=None, help="lineage name (default: that of the ledger's last line)")
    a.add_argument("--branch-of", default=None,
                   help="the first chunk of a new lineage forks from this lineage (e.g. a trial of other flags "
                        "from the same policy): its counts continue the parent's chunk that ends just before it")
    a.add_argument("--date", default=None, help="when the chunk ended, ISO 8601 UTC (default: now)")
    a.add_argument("--note", default=None)
    a.add_argument("--first-iteration", type=int, default=None, help="without --summary: the chunk's iterations")
    a.add_argument("--last-iteration", type=int, default=None)
    a.add_argument("--samples-per-iteration", type=int, default=None)
    a.add_argument("--wall-time-s", type=float, default=None)
    q = sub.add_parser("plot", help="plot the lineage against cumulative samples")
    q.add_argument("--ledger", default=str(DEFAULT_LEDGER))
    q.add_argument("--lineage", default=None,
                   help="this lineage and, for a branch, its parent up to the branch point (default: the last line's)")
    q.add_argument("--out", default="teacher_lineage.png")
    args = p.parse_args(argv)
    try:
        if args.command == "plot":
            from apt_warp.rl.ledger_plot import plot_ledger

            print(plot_ledger(args.ledger, args.out, lineage=args.lineage))
            return 0
        card = scorecard_entry(args.scorecard) if args.scorecard else None
        if args.summary:
            line = append_chunk(args.ledger, json.loads(Path(args.summary).read_text()), lineage=args.lineage,
                                branch_of=args.branch_of, card=args.card, start_policy=args.start_policy,
                                flags=args.flags, date_utc=args.date, summary_file=args.summary, scorecard=card,
                                note=args.note)
        else:
            need = ("first_iteration", "last_iteration", "samples_per_iteration", "card", "date", "note")
            missing = [f"--{n.replace('_', '-')}" for n in need if getattr(args, n) is None]
            if missing:
                raise LedgerError(f"without --summary, give {', '.join(missing)}")
            lines = read_ledger(args.ledger)
            lineage, previous = _continued(lines, args.lineage, args.branch_of, args.first_iteration)
            line = line_without_summary(previous, lineage=lineage, first_iteration=args.first_iteration,
                                        last_iteration=args.last_iteration,
                                        samples_per_iteration=args.samples_per_iteration, card=args.card,
                                        start_policy=args.start_policy, flags=args.flags, date_utc=args.date,
                                        wall_time_s=args.wall_time_s, note=args.note)
            line.scorecard = card
            if args.branch_of and previous.lineage != lineage:
                line.branch_of = args.branch_of
            append_line(args.ledger, line)
    except (ValueError, FileNotFoundError, KeyError) as e:  # LedgerError, bad JSON, an empty ledger to plot
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{args.ledger}: lineage {line.lineage!r} iterations {line.first_iteration}-{line.last_iteration}, "
          f"cumulative {line.cumulative_iterations} iterations, {line.cumulative_samples / 1e6:.1f} M samples")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
