"""Teacher checkpoint and policy-file sizes against the env count (what a GPU call must carry back).

    python -m bench.checkpoint_size                 # 2 and 8 envs, default preset, CPU

Runs one teacher iteration per env count (random decoders), measures ``model_0.pt`` and the policy
file of :func:`apt_warp.rl.checkpoint.write_policy_file`, and fits the per-env part of the
checkpoint (the env state) as the size difference over the env difference.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from bench.common import RESULTS_DIR, device_name, print_table, write_json


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", type=int, nargs=2, default=[2, 8])
    p.add_argument("--out", default=str(RESULTS_DIR / "checkpoint_size_cpu.json"))
    args = p.parse_args()
    import torch

    from apt_warp.cli import main as train_main
    from apt_warp.rl.checkpoint import write_policy_file

    torch.set_num_threads(1)
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for n in args.envs:
            out = Path(d) / f"n{n}"
            rc = train_main(["--task", "teacher", "--stub-decoders", "--num-envs", str(n), "--max-iterations", "1",
                             "--out", str(out)])
            if rc != 0:
                return rc
            policy = write_policy_file(out, Path(d) / f"policy{n}.pt")
            rows.append({"envs": n, "checkpoint_bytes": (out / "model_0.pt").stat().st_size,
                         "policy_file_bytes": policy.stat().st_size})
    (a, b) = rows
    per_env = (b["checkpoint_bytes"] - a["checkpoint_bytes"]) / (b["envs"] - a["envs"])
    print_table(rows, [("envs", "envs", "d"), ("checkpoint_bytes", "checkpoint [B]", ",d"),
                       ("policy_file_bytes", "policy file [B]", ",d")])
    print(f"per env: {per_env:,.0f} B of checkpoint (env state)")
    write_json(Path(args.out), {"device": device_name("cpu"), "preset": "default", "rows": rows,
                                "checkpoint_bytes_per_env": per_env})
    return 0


if __name__ == "__main__":
    sys.exit(main())
