"""tools/warp_kcache_cpu.py: CPU launches are recorded under the block size CUDA would use, compiled for sm_90
without a GPU, and named as Module.load looks them up on an sm_90 device; the packed parts unpack (the
kcache-restore way) into <WARP_CACHE_PATH>/<warp version>/<module id>/."""

import subprocess

import numpy as np
import pytest
import warp as wp

from tools import warp_kcache_cpu as kc

wp.init()
pytestmark = pytest.mark.skipif(90 not in wp._src.context.runtime.nvrtc_supported_archs,
                                reason="this warp.so has no NVRTC for sm_90")


@wp.kernel(module="unique")
def _kc_probe_kernel(x: wp.array(dtype=wp.float32), y: wp.array(dtype=wp.float32)):
    i = wp.tid()
    y[i] = 2.0 * x[i] + 1.0


def test_cpu_launches_become_sm90_files_that_module_load_would_find(tmp_path):
    root = tmp_path / "kc" / wp.config.version
    root.mkdir(parents=True)
    rec = kc.Recorder(str(root), 90, ["cubin", "ptx"])
    x = wp.array(np.arange(4, dtype=np.float32), device="cpu")
    y = wp.zeros(4, dtype=wp.float32, device="cpu")
    rec.install()
    try:
        wp.launch(_kc_probe_kernel, dim=4, inputs=[x], outputs=[y], device="cpu")  # CUDA default: 256
        wp.launch(_kc_probe_kernel, dim=4, inputs=[x], outputs=[y], device="cpu", block_dim=64)
        wp.launch(_kc_probe_kernel, dim=4, inputs=[x], outputs=[y], device="cpu")  # seen: no new entry
    finally:
        rec.uninstall()
    assert np.allclose(y.numpy(), 2.0 * np.arange(4) + 1.0)  # the CPU launches still ran
    module = _kc_probe_kernel.module
    assert [rec.entries[i]["block_dim"] for i in rec.order] == [256, 64]
    for ident, bd in zip(rec.order, (256, 64)):
        e = rec.entries[ident]
        assert ident == module.get_module_identifier(bd) and e["cpu_block_dim"] == 1 and e["ok"]
        assert set(e["files"]) == {"cubin", "ptx"}
        looks = {v["format"]: v for v in e["gpu_lookup"].values()}
        assert set(looks) == {"cubin", "ptx"}  # one driver case each
        for fmt, look in looks.items():
            assert look["output_arch"] == 90 and look["binary"] == f"{ident}/{ident}.sm90.{fmt}" == e["files"][fmt]
            assert (root / look["binary"]).stat().st_size > 0 and (root / look["meta"]).is_file()
    assert rec.order[0] != rec.order[1]  # the block size is part of the module hash

    out = tmp_path / "pack"
    info = kc.pack(tmp_path / "kc", out, None)
    assert info["parts"] == ["warp_kcache.tgz.00"]
    dest = tmp_path / "restored"
    dest.mkdir()
    subprocess.run(f"cat {out}/warp_kcache.tgz.* | tar -C {dest} -xzf -", shell=True, check=True)
    ident = rec.order[0]
    assert (dest / wp.config.version / ident / f"{ident}.sm90.cubin").is_file()
