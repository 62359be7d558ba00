"""tools/collect_gpu_results.py on a made-up device folder: bench files copied, one ledger line per chunk
the ledger lacks (a branch's first chunk and its resumes), the pretrained folder written, and a second
run appending nothing."""

import calendar
import io
import json
import tarfile

from test_ledger import SPI, summary

from apt_warp.rl.ledger import append_chunk, read_ledger
from tools.collect_gpu_results import main


def _add(tf, name, data: bytes, mtime: float):
    info = tarfile.TarInfo(name)
    info.size, info.mtime = len(data), mtime
    tf.addfile(info, io.BytesIO(data))


def test_chunks_of_a_warm_machine_become_ledger_lines_and_a_pretrained_folder(tmp_path, capsys):
    ledger = tmp_path / "ledger.jsonl"
    append_chunk(ledger, summary(0, 9), lineage="L")
    append_chunk(ledger, summary(10, 19), lineage="L")
    files_at, results, pre = tmp_path / "files", tmp_path / "results", tmp_path / "pre"
    files_at.mkdir()
    results.mkdir()
    t0 = calendar.timegm((2026, 12, 23, 17, 38, 0))
    chunks = {"teacher_training_summary_1738.json": summary(10, 14, terrain_mean_level=1.0),
              "teacher_training_summary_1746.json": summary(15, 24, terrain_mean_level=2.0)}
    with tarfile.open(files_at / "res.tgz", "w:gz") as tf:
        for k, (name, data) in enumerate(chunks.items()):
            first, last = data["first_iteration"], data["last_iteration"]
            data["per_iteration"] = [{"iteration": i} for i in range(first, last + 1)]
            _add(tf, name, json.dumps(data).encode(), t0 + 480 * k)
        _add(tf, "teacher_curves_1746.png", b"\x89PNG curves", t0)
        _add(tf, "env_throughput_quick_h200.json", b"{}", t0)
    (files_at / "teacher_policy.pt").write_bytes(b"policy")
    card = tmp_path / "scorecard.json"
    card.write_text(json.dumps({"policy_sha256": "ab" * 32, "summary": {"line": "scorecard it=24", "m1_passed": 5},
                                "m1": {"stand": {"pass": True}}}))
    argv = [str(files_at), "--results-dir", str(results), "--ledger", str(ledger), "--lineage", "B",
            "--scorecard", str(card),
            "--branch-of", "L", "--start-policy", "pretrained/x/teacher_policy.pt", "--flags", "--warm-start x",
            "--pretrained-dir", str(pre), "--lineage-note", "L at 9 -> B"]
    assert main(argv) == 0
    lines = [ln for ln in read_ledger(ledger) if ln.lineage == "B"]
    assert [(ln.first_iteration, ln.last_iteration) for ln in lines] == [(10, 14), (15, 24)]
    assert lines[0].branch_of == "L" and lines[0].start_policy == "pretrained/x/teacher_policy.pt"
    assert lines[0].flags == "--warm-start x" and lines[1].branch_of is None
    assert lines[1].start_policy.startswith("model_14.pt") and lines[1].flags.startswith("--resume")
    assert lines[0].scorecard is None and lines[1].scorecard["summary"]["m1_passed"] == 5
    assert [ln.cumulative_samples for ln in lines] == [15 * SPI, 25 * SPI]  # the branch forks after 9
    assert [ln.date_utc for ln in lines] == ["2026-12-23T17:38Z", "2026-12-23T17:46Z"]
    assert all(ln.summary_sha256 and ln.summary_file.startswith("res.tgz:teacher_training_summary_") for ln in lines)
    assert (results / "env_throughput_quick_h200.json").is_file()
    kept = json.loads((pre / "training_summary.json").read_text())
    assert kept["lineage"] == "L at 9 -> B" and [c["first_iteration"] for c in kept["chunks"]] == [10, 15]
    assert all("per_iteration" not in c for c in kept["chunks"])
    assert (pre / "teacher_policy.pt").read_bytes() == b"policy"
    assert (pre / "training_curves.png").read_bytes() == b"\x89PNG curves"
    capsys.readouterr()
    assert main(argv) == 0  # nothing new the second time
    assert len(read_ledger(ledger)) == 4 and "lineage 'B'" not in capsys.readouterr().out
