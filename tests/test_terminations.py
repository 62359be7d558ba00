"""kernels/terminations.py against a numpy statement of the same rules on random states."""

import numpy as np
import warp as wp

from apt_warp.env.config import TerminationConfig
from kernels.terminations import TERMINATION_REASONS, termination_kernel, termination_limits


def _reference(cfg, jq, jqd, force, base, t0, tn, clearance, roll, pitch, height, lo, hi):
    """Per rule, the [N] bool mask of the worlds it ends (keys: TERMINATION_REASONS)."""
    norm = np.linalg.norm
    with np.errstate(invalid="ignore"):
        bad = ~(np.isfinite(jq).all(1) & np.isfinite(jqd).all(1))
        bad |= (np.abs(jqd[:, 6:]) > cfg.max_joint_speed_rad_s).any(1) | (norm(jqd[:, :3], axis=1) > cfg.max_base_speed_m_s)
        q, m = jq[:, 7:], cfg.joint_limit_margin_rad
        return {
            "nonfinite": bad,
            "trunk_contact": norm(force[:, base], axis=1) > cfg.contact_force_N,
            "thigh_contact": (norm(force[:, t0:t0 + tn], axis=2) > cfg.contact_force_N).any(1),
            "body_clearance": (clearance < cfg.body_clearance_m).any(1),
            "roll_pitch": (np.abs(roll) > cfg.max_roll_rad) | (np.abs(pitch) > cfg.max_pitch_rad),
            "joint_limit": ((q < lo - m) | (q > hi + m)).any(1),
            "low_base": height < cfg.min_base_height_m,
        }


def test_termination_kernel_matches_the_rules():
    rng = np.random.default_rng(0)
    n, nj = 400, 12
    cfg = TerminationConfig(joint_limit_margin_rad=0.02, body_clearance_m=0.01)
    lo, hi = rng.uniform(-2.0, -0.5, nj).astype(np.float32), rng.uniform(0.5, 2.0, nj).astype(np.float32)
    # each rule fires in a few per cent of the worlds
    jq = np.concatenate([rng.normal(0, 1, (n, 7)), rng.uniform(1.003 * lo, 1.003 * hi, (n, nj))], 1).astype(np.float32)
    jqd = np.concatenate([rng.normal(0, 6, (n, 6)), rng.normal(0, 40, (n, nj))], 1).astype(np.float32)
    force = (rng.normal(0, 2, (n, 9, 3)) * (rng.random((n, 9, 1)) < 0.01)).astype(np.float32)
    clearance = rng.uniform(0.002, 0.5, (n, 5)).astype(np.float32)
    roll, pitch = rng.normal(0, 0.45, n).astype(np.float32), rng.normal(0, 0.45, n).astype(np.float32)
    height = rng.uniform(0.14, 0.6, n).astype(np.float32)
    jq[50, 7 + 3] = hi[3] + 0.05  # beyond a joint limit by more than the margin
    jq[51, 7 + 5] = lo[5] - 0.03
    jq[52, 7 + 0] = hi[0] + 0.01  # within the margin: no termination from it
    jqd[53, :3] = (25.0, 20.0, 0.0)  # base at 32 m/s: blown up
    # a few non-finite worlds, one NaN per world, in different places
    for w, (arr, col) in zip(range(0, 40, 4), [(jq, 3), (jqd, 8), (jq, 10), (jqd, 0)] * 3):
        arr[w, col] = np.nan if w % 8 else np.inf
    jqd[1, 9] = 200.0  # finite but blown up
    dev = "cpu"
    a = lambda x, dt=wp.float32: wp.array(x, dtype=dt, device=dev)  # noqa: E731
    term, nonfin = wp.zeros(n, dtype=wp.bool, device=dev), wp.zeros(n, dtype=wp.bool, device=dev)
    reason, limit_joint = wp.zeros(n, dtype=wp.int32, device=dev), wp.zeros(n, dtype=wp.int32, device=dev)
    part = wp.zeros(n, dtype=wp.int32, device=dev)
    wp.launch(termination_kernel, dim=n,
              inputs=[termination_limits(cfg), a(jq), a(jqd), a(force, wp.vec3), 4, 5, 4, a(clearance), a(roll), a(pitch),
                      a(height), a(lo), a(hi)], outputs=[term, nonfin, reason, limit_joint, part], device=dev)
    rules = _reference(cfg, jq, jqd, force, 4, 5, 4, clearance, roll, pitch, height, lo, hi)
    assert set(rules) == set(TERMINATION_REASONS)
    want_bad = rules["nonfinite"]
    want_term = np.logical_or.reduce(list(rules.values()))
    assert 0.1 < want_term.mean() < 0.95 and want_bad.sum() >= 10  # both outcomes are exercised
    assert want_term[[50, 51, 53]].all() and want_bad[53] and not want_bad[[50, 51]].any()
    np.testing.assert_array_equal(nonfin.numpy(), want_bad)
    np.testing.assert_array_equal(term.numpy(), want_term)
    bits = reason.numpy()
    for k, name in enumerate(TERMINATION_REASONS):  # every rule fires somewhere and its bit says so
        assert rules[name].any(), name
        np.testing.assert_array_equal((bits >> k) & 1 == 1, rules[name], err_msg=name)
    assert np.array_equal(bits != 0, want_term)
    with np.errstate(invalid="ignore"):
        over = np.maximum(lo - jq[:, 7:], jq[:, 7:] - hi) - cfg.joint_limit_margin_rad
    want_joint = np.where((over > 0).any(1), np.nanargmax(np.where(over > 0, over, -np.inf), axis=1), -1)
    np.testing.assert_array_equal(limit_joint.numpy(), want_joint)
    assert limit_joint.numpy()[50] == 3 and limit_joint.numpy()[51] == 5 and limit_joint.numpy()[52] in (-1, 0)
    under = cfg.body_clearance_m - clearance  # the part deepest below the limit, where any is
    want_part = np.where((under > 0).any(1), np.argmax(np.where(under > 0, under, -np.inf), axis=1), -1)
    assert (want_part >= 0).sum() >= 5
    np.testing.assert_array_equal(part.numpy(), want_part)
