"""tools/device_lean.sh: hiding the large tracked files that no GPU stage reads, and putting them back.

Runs the real script in a throw-away git repository (a copy of the script at its tools/ path)."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _sh(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "tools/device_lean.sh", *args], cwd=cwd, capture_output=True, text=True)


@pytest.fixture()
def repo(tmp_path: Path) -> Path:
    if shutil.which("git") is None:
        pytest.skip("needs git")
    (tmp_path / "tools").mkdir()
    shutil.copy(REPO / "tools" / "device_lean.sh", tmp_path / "tools" / "device_lean.sh")
    files = {"pretrained/tvae/apt_module.pt": 200_000, "pretrained/run/teacher_policy.pt": 300_000,
             "pretrained/old/teacher_policy.pt": 300_000, "bench/results/card.png": 150_000,
             "robots/mesh.stl": 500_000, "small.json": 1_000}
    for rel, size in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(bytes(i % 251 for i in range(size)))
    for cmd in (["init", "-q"], ["add", "."], ["-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "x"]):
        subprocess.run(["git", *cmd], cwd=tmp_path, check=True)
    return tmp_path


def test_hide_removes_only_the_large_unkept_files_and_restore_brings_them_back(repo: Path):
    r = _sh(repo, "hide", "pretrained/run/teacher_policy.pt")
    assert r.returncode == 0, r.stderr
    gone = {"pretrained/old/teacher_policy.pt", "bench/results/card.png"}
    kept = {"pretrained/tvae/apt_module.pt", "pretrained/run/teacher_policy.pt", "robots/mesh.stl", "small.json"}
    assert all(not (repo / g).exists() for g in gone)
    assert all((repo / k).exists() for k in kept)
    assert "hidden: 2 files" in _sh(repo, "status").stdout
    again = _sh(repo, "hide")
    assert again.returncode == 3 and "restore first" in again.stderr
    r = _sh(repo, "restore")
    assert r.returncode == 0, r.stderr
    assert all((repo / g).exists() for g in gone)
    assert subprocess.run(["git", "status", "--short"], cwd=repo, capture_output=True, text=True).stdout.strip() == ""
    assert "nothing is hidden" in _sh(repo, "status").stdout


def test_a_keep_path_that_does_not_exist_is_an_error(repo: Path):
    r = _sh(repo, "hide", "pretrained/none/teacher_policy.pt")
    assert r.returncode == 2 and "does not exist" in r.stderr
    assert (repo / "bench/results/card.png").exists()
