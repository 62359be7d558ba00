"""tools/gpu_suite.sh's teacher-bg / teacher-wait: one training process across a lending's calls.

The shell logic runs for real; ``python train.py`` is a fake that writes three checkpoints a second apart, and
``apt_warp.rl.checkpoint.write_policy_file`` (imported by ``python -c``) a fake that copies the newest one, so the test needs no GPU, torch
or Warp."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

FAKE_PYTHON = """#!/usr/bin/env bash
for a in "$@"; do [ "$a" = train.py ] && train=1; done
# python -c: the fake checkpoint module first (sys.path[0] is the cwd, the repository, for -c)
if [ -z "$train" ] && [ "$1" = -c ]; then exec {real} -c "import sys; sys.path.insert(0, '{pkg}')
$2"; fi
if [ -z "$train" ]; then exec {real} "$@"; fi
out=""; prev=""; for a in "$@"; do [ "$prev" = --out ] && out="$a"; prev="$a"; done
mkdir -p "$out"; echo "$@" > "$out/args"; echo "[teacher] set-up took 0.0 s; the loop starts"
for i in 0 1 2; do sleep "${{FAKE_IT_S:-1}}"; echo "Learning iteration $i/3"; echo "model $i" > "$out/model_$i.pt"; done
echo '{{}}' > "$out/training_summary.json"
"""

FAKE_CHECKPOINT = '''from pathlib import Path
import shutil


def write_policy_file(src, dst):
    models = sorted(Path(src).glob("model_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
    if not models:
        raise FileNotFoundError(f"{src}: no model_<iteration>.pt")
    shutil.copyfile(models[-1], dst)
    return Path(dst)
'''


@pytest.fixture()
def suite(tmp_path):
    if shutil.which("setsid") is None:
        pytest.skip("setsid (util-linux) is not installed")
    fake_bin, fake_pkg = tmp_path / "bin", tmp_path / "pkg"
    (fake_pkg / "apt_warp" / "rl").mkdir(parents=True)
    fake_bin.mkdir()
    (fake_pkg / "apt_warp" / "__init__.py").write_text("")
    (fake_pkg / "apt_warp" / "rl" / "__init__.py").write_text("")
    (fake_pkg / "apt_warp" / "rl" / "checkpoint.py").write_text(FAKE_CHECKPOINT)
    py = fake_bin / "python"
    py.write_text(FAKE_PYTHON.format(real=sys.executable, pkg=fake_pkg))
    py.chmod(0o755)
    dirs = {k: tmp_path / k for k in ("out", "res", "art", "bgout")}
    env = {**os.environ, "PATH": f"{fake_bin}:{os.environ['PATH']}",
           "DEVICE": "cpu", "GRAPHED": "off", "OUT": str(dirs["out"]), "RES": str(dirs["res"]),
           "ART": str(dirs["art"]), "BG_OUT": str(dirs["bgout"]), "FAKE_IT_S": "1"}

    def run(*stages, **extra):
        e = {**env, **{k: str(v) for k, v in extra.items()}}
        return subprocess.run(["bash", "tools/gpu_suite.sh", *stages], cwd=REPO, env=e, capture_output=True,
                              text=True, timeout=120).stdout

    yield run, dirs
    pid_file = dirs["art"] / "bg.pid"
    if pid_file.exists():  # never leave a fake run behind
        try:
            os.killpg(int(pid_file.read_text()), signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


def test_teacher_bg_returns_at_once_and_wait_collects_its_files(suite):
    run, dirs = suite
    t0 = time.monotonic()
    text = run("teacher-bg", SUITE_END=int(time.time()) + 120, TEACHER_ARGS="--warm-start pretrained/x.pt")
    assert time.monotonic() - t0 < 2.5, "teacher-bg must not wait for the training"
    assert "teacher-bg: pid" in text
    assert "already running" in run("teacher-bg", SUITE_END=int(time.time()) + 120)
    # before the end: a snapshot of the newest checkpoint (or none yet), and the run goes on
    first = dirs["art"] / "teacher" / "model_0.pt"
    for _ in range(200):  # the fake's first checkpoint, a second into its loop
        if first.exists():
            break
        time.sleep(0.1)
    early = run("teacher-wait", WAIT_END=int(time.time()))
    assert "still training; snapshot" in early
    assert (dirs["out"] / "teacher_policy.pt").read_text().startswith("model ")
    done = run("teacher-wait", WAIT_END=int(time.time()) + 60)
    assert "teacher-bg has ended" in done
    assert (dirs["out"] / "teacher_policy.pt").read_text() == "model 2\n"
    assert list(dirs["out"].glob("teacher_full_model_2.part*")), "the full checkpoint comes back too"
    args = (dirs["art"] / "teacher" / "args").read_text()
    assert "--warm-start pretrained/x.pt" in args
    assert "--max-iterations 100000000" in args, "a chunk with a deadline is bounded by it, not the preset's total"


def test_a_chunk_keeps_the_max_iterations_its_command_names(suite):
    run, dirs = suite
    run("teacher", SUITE_END=int(time.time()) + 120, TEACHER_ARGS="--max-iterations 12000", FAKE_IT_S=0)
    args = (dirs["art"] / "teacher" / "args").read_text().split()
    assert args.count("--max-iterations") == 1 and args[args.index("--max-iterations") + 1] == "12000"


def test_teacher_wait_tells_a_killed_run_from_a_finished_one(suite):
    run, dirs = suite
    run("teacher-bg", SUITE_END=int(time.time()) + 120, FAKE_IT_S=5)
    pid = int((dirs["art"] / "bg.pid").read_text())
    os.killpg(pid, signal.SIGKILL)  # its own session: the group is the whole run
    time.sleep(0.5)
    text = run("teacher-wait", WAIT_END=int(time.time()) + 30)
    assert "teacher-bg is gone before its end" in text
    assert not (dirs["out"] / "teacher_policy.pt").exists()


def test_teacher_bg_needs_a_deadline(suite):
    run, dirs = suite
    text = subprocess.run(["bash", "-c", "unset SUITE_END; bash tools/gpu_suite.sh teacher-bg"], cwd=REPO,
                          env={k: v for k, v in os.environ.items() if k != "SUITE_END"} | {
                              "OUT": str(dirs["out"]), "RES": str(dirs["res"]), "ART": str(dirs["art"])},
                          capture_output=True, text=True, timeout=30)
    assert "teacher-bg needs SUITE_END" in text.stderr
    assert not (dirs["art"] / "bg.pid").exists()
