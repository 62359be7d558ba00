"""The env's graphed segments, checked on the CPU by emulating CUDA-graph semantics.

A CUDA graph records the kernels of one call and replays exactly those later: the same tensors, the
same Warp launch arguments, Python-side values frozen, no host syncs and no RNG possible. Here the
"capture" records every torch op (at the dispatcher) and Warp launch of a segment's call, and a
"replay" re-executes the recorded ops on the recorded tensors without running the Python code.
An env stepped this way must match a plain env exactly, across resets, schedule changes of the
training iteration and a change of the terrain-level cap.
"""

import pytest
import torch
import warp as wp

from apt_warp.env import AptEnv, EnvConfig
from apt_warp.graphs import StepGraphs
from apt_warp.layouts import ACTION
from apt_warp.tvae.frozen import FrozenDecoders
from graph_emulation import Recorder, replay


class _Tape(list):
    """Recorded ops; ``ran``: the recording call executed them already (a real capture does not)."""

    ran = True


class EmulatedGraphs(StepGraphs):
    """:class:`StepGraphs` (its warm-up, capture-once and fallback logic) with capture and replay done
    on the CPU."""

    def __init__(self, warmup_calls: int = 2):
        super().__init__(enabled=False, device=torch.device("cpu"), warmup_calls=warmup_calls)
        self._available = True
        self.enabled = True

    def _capture(self, fn) -> _Tape:
        tape = _Tape()
        launch = wp.launch

        def recording_launch(*args, **kwargs):
            tape.append(("warp", launch, args, kwargs, None))
            return launch(*args, **kwargs)

        wp.launch = recording_launch
        try:
            with Recorder(tape):
                fn()
        finally:
            wp.launch = launch
        return tape

    @staticmethod
    def _replay(tape: _Tape) -> None:
        if tape.ran:  # the replay that follows a capture: the recording call did the work
            tape.ran = False
            return
        replay(tape)


def _reference_frames():
    """Two dataset-like frames (one slower than the vx curriculum's 1.5 m/s start, one faster)."""
    from apt_warp.env.reference import ReferenceFrames
    from robots import load_robot_spec

    q = torch.as_tensor(load_robot_spec().q_default_rad, dtype=torch.float32) + 0.05
    two = lambda v: torch.as_tensor(v, dtype=torch.float32).expand(2, -1).clone()  # noqa: E731
    return ReferenceFrames(joint_pos=two(q), joint_vel=two([0.3] * 12), base_height=torch.tensor([0.5, 0.52]),
                           pitch=torch.tensor([0.05, -0.05]), lin_vel_b=two([1.0, 0.0, 0.1]),
                           ang_vel_b=two([0.0, 0.2, 0.0]), speed=torch.tensor([1.0, 3.0]))


def _env(seed=2, reference_share=0.0):
    cfg = EnvConfig.preset("obstacles", num_envs=6, seed=seed, episode_length_s=0.15)
    cfg.commands.resample_s = 0.05
    # the vx curriculum's tally runs inside the post-physics segment, its update outside: both covered
    cfg.commands.vx_curriculum, cfg.commands.vx_curriculum_interval_s = True, 0.1
    cfg.randomization.reference_init_share = reference_share
    return AptEnv(cfg, decoders=FrozenDecoders.random_init(seed=cfg.seed), reference=_reference_frames() if reference_share else None)


@pytest.mark.parametrize("reference_share", [0.0, 0.5], ids=["stance-resets", "reference-resets"])
def test_replayed_segments_match_the_plain_step(reference_share):
    torch.set_num_threads(1)
    plain, graphed = _env(reference_share=reference_share), _env(reference_share=reference_share)
    graphed.graphs = EmulatedGraphs()
    g = torch.Generator().manual_seed(0)
    resets = 0
    for k in range(40):
        if k == 15:  # the schedules move with the iteration; the level cap is lifted
            for e in (plain, graphed):
                e.set_training_iteration(400)
                e.set_curriculum_max_level(None)
        if k == 5:
            for e in (plain, graphed):
                e.set_curriculum_max_level(0)
        a = 0.8 * torch.randn(6, ACTION.dim, generator=g)
        obs_p, rew_p, done_p, ext_p = plain.step(a)
        obs_g, rew_g, done_g, ext_g = graphed.step(a)
        for key in obs_p.keys():
            assert torch.equal(obs_p[key], obs_g[key]), (k, key)
        assert torch.equal(rew_p, rew_g) and torch.equal(done_p, done_g), k
        assert torch.equal(ext_p["time_outs"], ext_g["time_outs"]), k
        for key, v in ext_p["log"].items():
            assert torch.equal(torch.as_tensor(v), torch.as_tensor(ext_g["log"][key])), (k, key)
        resets += int(done_p.sum())
    assert sorted(graphed.graphs.captured) == ["observations", "post_physics", "pre_physics", "reset"]
    assert resets >= 6  # episodes of 15 steps: every world reset at least once while replaying
    assert torch.equal(plain.curriculum.env_level, graphed.curriculum.env_level)
    assert torch.equal(plain.commands.vx_max, graphed.commands.vx_max)
    assert torch.equal(plain.commands.episode_s, graphed.commands.episode_s)


def test_the_recorder_refuses_host_syncs_and_rng():
    x = torch.ones(3)
    for fn, what in ((lambda: x.sum().item(), "host sync"), (lambda: torch.rand(3), "RNG")):
        graphs = EmulatedGraphs(warmup_calls=0)
        with pytest.raises(AssertionError, match=what):
            graphs.run("bad", fn)


def test_a_replayed_step_from_a_loaded_state_matches_the_plain_step():
    """The CPU side of ``bench/env_graph_check.py``: load a saved state into the captured buffers, replay one
    step, then take the same step plainly from the same state; both must agree across resets."""
    torch.set_num_threads(1)
    env = _env(seed=3)
    env.graphs = EmulatedGraphs()
    g = torch.Generator().manual_seed(1)
    draw = lambda: 0.8 * torch.randn(6, ACTION.dim, generator=g)  # noqa: E731
    for _ in range(6):  # the segments get captured
        env.step(draw())
    resets = 0
    for _ in range(12):
        actions, saved = draw(), env.state_dict()
        env.load_state_dict(saved)
        obs_g, rew_g, done_g, _ = env.step(actions)
        obs_g = {k: v.clone() for k, v in obs_g.items()}
        rew_g, done_g = rew_g.clone(), done_g.clone()
        env.graphs.enabled = False
        env.load_state_dict(saved)
        obs_p, rew_p, done_p, _ = env.step(actions)
        env.graphs.enabled = True
        for key in obs_p.keys():
            assert torch.equal(obs_p[key], obs_g[key]), key
        assert torch.equal(rew_p, rew_g) and torch.equal(done_p, done_g)
        resets += int(done_p.sum())
    assert sorted(env.graphs.captured) == ["observations", "post_physics", "pre_physics", "reset"]
    assert resets >= 1
