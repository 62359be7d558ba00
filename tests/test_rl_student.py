"""The student's exteroceptive encoder (apt_warp/rl/student.py): table S5 sizes, the GRU recurrence
against a hand-rolled torch GRU cell, per-env resets, the truncation of the gradient, the
sensor-ablation variants and the depth preprocessing against a closed form."""

import pytest
import torch

from apt_warp.layouts import EXTERO_LATENT_DIM, POLICY
from apt_warp.env.observations import preprocess_depth
from apt_warp.rl.student import StudentEncoder, StudentEncoderConfig

N = 3


def _inputs(cfg, n=N, seed=0):
    g = torch.Generator().manual_seed(seed)
    depth = torch.rand(n, cfg.depth_frames, *cfg.depth_hw, generator=g) - 0.5
    return depth, torch.randn(n, cfg.lidar_dim, generator=g), torch.randn(n, POLICY.dim, generator=g)


def test_sizes_follow_table_s5():
    enc = StudentEncoder()
    convs = [m for m in enc.cnn.modules() if isinstance(m, torch.nn.Conv2d)]
    assert [(c.in_channels, c.out_channels, c.kernel_size, c.stride) for c in convs] == \
        [(10, 32, (5, 5), (1, 1)), (32, 64, (3, 3), (1, 1))]
    assert sum(isinstance(m, torch.nn.MaxPool2d) for m in enc.cnn.modules()) == 2
    assert [type(m).__name__ for m in enc.cnn][:4] == ["Conv2d", "LeakyReLU", "MaxPool2d", "Conv2d"]
    # 58 x 87 -> conv5 54 x 83 -> pool 27 x 42 -> conv3 25 x 40 -> pool 13 x 20, 64 channels
    assert enc.cnn_head.in_features == 64 * 13 * 20 and enc.cnn_head.out_features == 128
    lin = [m for m in enc.mlp.modules() if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in lin] == [(128 + 45 + POLICY.dim, 256), (256, 128), (128, 64),
                                                              (64, 32)]
    assert isinstance(enc.rnn.rnn, torch.nn.GRU) and enc.rnn.rnn.hidden_size == 512 and enc.rnn.rnn.num_layers == 1
    assert enc.head.out_features == EXTERO_LATENT_DIM == 32


def test_recurrence_matches_a_gru_cell_and_stays_in_tanh_range():
    torch.manual_seed(0)
    enc = StudentEncoder()
    cfg = enc.cfg
    steps = [_inputs(cfg, seed=k) for k in range(3)]
    w = enc.rnn.rnn
    cell = torch.nn.GRUCell(cfg.mlp_embedding_dim, cfg.gru_hidden_dim)
    with torch.no_grad():
        for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
            getattr(cell, name).copy_(getattr(w, f"{name}_l0"))
        h = torch.zeros(N, cfg.gru_hidden_dim)
        for x in steps:
            out = enc(*x)
            h = cell(enc.embed(*x), h)
            torch.testing.assert_close(out, torch.tanh(enc.head(h)), atol=1e-5, rtol=1e-5)
            assert out.shape == (N, 32) and out.abs().max() < 1.0


def test_reset_clears_only_the_done_envs():
    torch.manual_seed(1)
    enc = StudentEncoder()
    x0, x1 = _inputs(enc.cfg, seed=0), _inputs(enc.cfg, seed=1)
    with torch.no_grad():
        enc(*x0)
        before = enc.get_hidden_state().clone()
        enc.reset(torch.tensor([0, 1, 0]))
        h = enc.get_hidden_state()
        assert torch.equal(h[:, [0, 2]], before[:, [0, 2]]) and torch.all(h[:, 1] == 0)
        out = enc(*x1)
        fresh = StudentEncoder()
        fresh.load_state_dict(enc.state_dict())
        # env 1 continues as if it had just started
        single = tuple(t[1:2] for t in x1)
        torch.testing.assert_close(out[1:2], fresh(*single), atol=1e-6, rtol=1e-6)


@pytest.mark.parametrize("cut", [False, True])
def test_detach_truncates_the_gradient(cut):
    torch.manual_seed(2)
    enc = StudentEncoder()
    x0, x1 = _inputs(enc.cfg, seed=0), _inputs(enc.cfg, seed=1)
    depth0 = x0[0].clone().requires_grad_(True)
    enc(depth0, *x0[1:])
    if cut:
        enc.detach_hidden_state()
    enc(*x1).sum().backward()
    assert (depth0.grad is None) == cut  # step 1's loss reaches step 0's input only through the state


@pytest.mark.parametrize("use_depth,use_lidar", [(False, True), (True, False)])
def test_ablation_variants_drop_their_branch(use_depth, use_lidar):
    cfg = StudentEncoderConfig(use_depth=use_depth, use_lidar=use_lidar)
    enc = StudentEncoder(cfg)
    depth, lidar, proprio = _inputs(cfg)
    assert hasattr(enc, "cnn") == use_depth
    first = next(m for m in enc.mlp.modules() if isinstance(m, torch.nn.Linear))
    assert first.in_features == POLICY.dim + 45 * use_lidar + 128 * use_depth
    out = enc(depth if use_depth else None, lidar if use_lidar else None, proprio)
    assert out.shape == (N, 32)
    with pytest.raises(ValueError):  # the branch it has needs its input
        enc(None if use_depth else depth, None if use_lidar else lidar, proprio)
    with pytest.raises(ValueError):
        StudentEncoderConfig(use_depth=False, use_lidar=False)


def test_preprocess_depth_clips_resizes_and_centres():
    far, h, w = 3.0, 60, 106
    r, c = torch.meshgrid(torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64), indexing="ij")
    img = (0.5 + 0.02 * r + 0.01 * c).float()  # linear, inside [0, far]: bilinear resampling keeps it exact
    out = preprocess_depth(img[None], far)[0].double()
    assert out.shape == (58, 87)
    # destination pixel centre -> source coordinate (half-pixel convention), clamped at the border
    ys = ((torch.arange(58, dtype=torch.float64) + 0.5) * h / 58 - 0.5).clamp(0, h - 1)
    xs = ((torch.arange(87, dtype=torch.float64) + 0.5) * w / 87 - 0.5).clamp(0, w - 1)
    want = (0.5 + 0.02 * ys[:, None] + 0.01 * xs[None, :]) / far - 0.5
    torch.testing.assert_close(out, want, atol=1e-5, rtol=0)
    clipped = preprocess_depth(torch.tensor([-1.0, 9.0]).repeat_interleave(h * w // 2).reshape(1, h, w), far)
    assert clipped.min() == -0.5 and clipped.max() == 0.5  # below 0 -> 0 m, beyond far -> far
    const = preprocess_depth(torch.full((2, 4, h, w), 1.5), far)  # leading axes kept
    assert const.shape == (2, 4, 58, 87) and torch.allclose(const, torch.zeros_like(const))
