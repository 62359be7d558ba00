"""FrozenDecoders, the RL action prior: equal to the trained decoders, frozen, HAA = 0, ONNX."""

import numpy as np
import pytest
import torch

from apt_warp.tvae.config import TVAENetConfig
from apt_warp.tvae.frozen import FrozenDecoders, haa_mask
from apt_warp.tvae.model import TorqueDecoder

torch.set_num_threads(1)
HAA = [0, 3, 6, 9]


def _decoders(cfg, seed=0):
    """Two decoders with non-trivial LayerNorm affines and torque normalisers (so folding matters)."""
    torch.manual_seed(seed)
    decs = [TorqueDecoder(cfg) for _ in range(2)]
    for d in decs:
        for m in d.modules():
            if isinstance(m, torch.nn.LayerNorm):
                m.weight.data.uniform_(0.5, 1.5)
                m.bias.data.normal_(0, 0.3)
        d.torque_norm.std.copy_(torch.rand(12) * 30 + 1)
        d.torque_norm.mean.copy_(torch.randn(12) * 5)
        d.eval()
    return decs


def _reference(decs, z, gait):
    with torch.no_grad():
        out = torch.stack([d(z) for d in decs])[gait, torch.arange(len(z))]
    out[:, HAA] = 0
    return out


@pytest.mark.parametrize("cfg", [TVAENetConfig(), TVAENetConfig(d_model=16, num_heads=4, ff_dim=16, num_layers=3)])
def test_frozen_equals_the_trained_decoders_per_env(cfg):
    decs = _decoders(cfg)
    frozen = FrozenDecoders(decs)
    g = torch.Generator().manual_seed(1)
    z = torch.randn(257, 16, generator=g) * 2
    gait = torch.randint(0, 2, (257,), generator=g)
    out = frozen(z, gait)
    ref = _reference(decs, z, gait)
    scale = ref.abs().max()
    assert (out - ref).abs().max() <= 1e-5 * scale
    # a batch of one gait is the same as that gait's rows in the mixed batch
    only_bound = frozen(z, torch.ones_like(gait))
    assert torch.equal(out[gait == 1], only_bound[gait == 1])
    both = frozen.all_gaits(z)  # [N, 2, 12]
    assert both.shape == (257, 2, 12)
    assert torch.equal(both[torch.arange(257), gait], out)


def test_frozen_has_no_trainable_state_and_builds_no_graph():
    frozen = FrozenDecoders(_decoders(TVAENetConfig()))
    assert list(frozen.parameters()) == []
    assert all(not b.requires_grad for b in frozen.buffers())
    z = torch.randn(8, 16, requires_grad=True)
    out = frozen(z, torch.zeros(8, dtype=torch.long))
    assert not out.requires_grad and out.grad_fn is None
    with torch.inference_mode():
        assert frozen(z.detach(), torch.zeros(8, dtype=torch.long)).shape == (8, 12)


def test_haa_torques_are_exactly_zero():
    assert haa_mask().tolist() == [i not in HAA for i in range(12)]
    frozen = FrozenDecoders(_decoders(TVAENetConfig()))
    z = torch.randn(64, 16) * 50
    for gait in (0, 1):
        out = frozen(z, torch.full((64,), gait))
        assert torch.all(out[:, HAA] == 0)
        assert torch.all(out[:, [i for i in range(12) if i not in HAA]].abs().sum(0) > 0)
    out = frozen(torch.full((2, 16), float("nan")), torch.tensor([0, 1]))
    assert torch.all(out[:, HAA] == 0)  # the mask, not only zero weights


def test_random_init_stub_is_deterministic_and_scaled():
    a = FrozenDecoders.random_init("cpu", seed=3, torque_scale_Nm=20.0)
    b = FrozenDecoders.random_init("cpu", seed=3, torque_scale_Nm=20.0)
    c = FrozenDecoders.random_init("cpu", seed=4, torque_scale_Nm=20.0)
    z, gait = torch.randn(32, 16), torch.randint(0, 2, (32,))
    assert torch.equal(a(z, gait), b(z, gait))
    assert not torch.equal(a(z, gait), c(z, gait))
    assert a(z, gait).shape == (32, 12) and 1.0 < a(z, gait).abs().max() < 500.0
    state = torch.get_rng_state()
    FrozenDecoders.random_init(seed=9)
    assert torch.equal(state, torch.get_rng_state())  # does not disturb the caller's RNG


def test_onnx_export_matches_onnxruntime(tmp_path):
    ort = pytest.importorskip("onnxruntime")
    frozen = FrozenDecoders(_decoders(TVAENetConfig(), seed=2))
    path = frozen.export_onnx(tmp_path / "decoders.onnx", num_envs=4)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    g = torch.Generator().manual_seed(0)
    for n in (1, 7, 300):  # the env axis is dynamic
        z = torch.randn(n, 16, generator=g) * 2
        gait = torch.randint(0, 2, (n,), generator=g)
        got = sess.run(["torque"], {"latent": z.numpy(), "gait": gait.numpy()})[0]
        want = frozen(z, gait).numpy()
        assert got.shape == (n, 12)
        assert np.abs(got - want).max() <= 1e-5 * max(1.0, np.abs(want).max())
        assert np.all(got[:, HAA] == 0)


def test_folding_happens_on_the_decoders_device():
    """The TVAE stage folds decoders that live on the GPU; the 'meta' device stands in for it here (a
    CPU-made mask once met GPU weights there, and the paper run on the H100 failed at its very end)."""
    decs = [TorqueDecoder(TVAENetConfig()).to("meta") for _ in range(2)]
    frozen = FrozenDecoders(decs)
    assert {b.device.type for b in frozen.buffers()} == {"meta"}
