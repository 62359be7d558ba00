"""Lane curriculum: promotion, demotion, clamping, top-level wrap, spawn origins, checkpoint round trip."""

import numpy as np
import pytest
import torch
import warp as wp

from terrains import TerrainConfig, generate_terrain
from terrains.curriculum import CurriculumConfig, LaneCurriculum

wp.config.quiet = True
N = 64


@pytest.fixture(scope="module")
def terrain():
    return generate_terrain(TerrainConfig(types=("flat", "gap", "hurdle"), lane_width_m=1.0, num_sections=2), device="cpu")


def test_initial_assignment(terrain):
    cur = LaneCurriculum(terrain, N, seed=0)
    assert torch.equal(cur.env_type, torch.arange(N) % 3)
    assert set(cur.env_level.tolist()) == {0, 1}  # the two flat levels
    lanes = cur.env_lane
    assert torch.equal(torch.as_tensor(terrain.lanes.column)[lanes], cur.env_type)
    assert torch.equal(torch.as_tensor(terrain.lanes.level)[lanes], cur.env_level)


def test_spread_per_type_and_over_the_levels(terrain):
    cur = LaneCurriculum(terrain, 6, seed=0)  # types dealt round robin: flat, gap, hurdle, flat, gap, hurdle
    cur.env_level.copy_(torch.tensor([0, 3, 5, 2, 7, 5]))
    assert cur.type_names == ("flat", "gap", "hurdle")
    assert torch.allclose(cur.type_mean_levels(), torch.tensor([1.0, 5.0, 5.0]))
    want = np.bincount([0, 3, 5, 2, 7, 5], minlength=cur.num_levels) / 6
    assert torch.allclose(cur.level_shares(), torch.as_tensor(want, dtype=torch.float32))


def test_type_weights_deal_envs_in_proportion(terrain):
    cur = LaneCurriculum(terrain, 60, cfg=CurriculumConfig(type_weights=(1.0, 2.0, 3.0)))
    assert torch.bincount(cur.env_type).tolist() == [10, 20, 30]


def fwd(x) -> torch.Tensor:
    """(n, 2) displacements straight along the lane (+x) [m]."""
    x = torch.as_tensor(x, dtype=torch.float32).reshape(-1)
    return torch.stack([x, torch.zeros_like(x)], dim=1)


def test_promote_demote_stay_and_clamp(terrain):
    cur = LaneCurriculum(terrain, N, seed=0)
    p = cur.promote_distance_m
    cur.env_level[:] = 5
    ids = torch.arange(7)
    c = torch.tensor([20.0, 20.0, 20.0, 3.0, 0.0, 20.0, 20.0])
    disp = torch.tensor([
        [p + 0.1, 0.0],   # crossed its first obstacle: up, though it did not follow its 20 m command
        [5.0, 0.0],       # short of the obstacle, under half its command: down
        [p - 0.1, 8.0],   # far (norm > 0.5c) but sideways, never past the obstacle: stays
        [p - 0.1, 0.0],   # followed a short command, not past the obstacle: stays
        [0.0, 0.0],       # standing command, stood: stays
        [-p - 1.0, 0.0],  # walked backwards as far: no promotion, and under half its command
        [p, 0.0],         # exactly at the promotion distance: up
    ])
    cur.update(ids, disp, c)
    assert cur.env_level[:7].tolist() == [6, 4, 5, 5, 5, 4, 6]
    cur.env_level[:] = 0
    cur.update(torch.arange(2), fwd([0.0, 0.0]), torch.tensor([20.0, 20.0]))
    assert cur.env_level[:2].tolist() == [0, 0]  # no level below 0


def test_default_promotion_distance_clears_every_first_obstacle_on_the_heightfield():
    """Measured from the heights: along each lane's centre line from its spawn point, the surface of
    the first section (flat ground elsewhere: no roughness) is back at ground level past the default
    promotion distance, for every obstacle type at its longest (top level), and still off it just
    before the longest one's end (the distance is not needlessly long)."""
    cfg = TerrainConfig(types=("stairs", "stepping_stones", "hurdle", "high_step", "gap"), lane_width_m=1.0,
                        num_sections=2, roughness=False, seed=3)
    course = generate_terrain(cfg, device="cpu")
    cur = LaneCurriculum(course, 8)
    assert cur.promote_distance_m == pytest.approx(cfg.first_obstacle_end_m)
    top = cfg.num_levels - 1
    xs = np.arange(0.0, cfg.section_length_m, 0.5 * cfg.resolution_m)
    last_off = {}
    for name in cfg.types:
        lane = course.lane_index(name, top)
        ox, oy, oz = course.lane_origins[lane]
        h = course.height_at(ox + xs, np.full_like(xs, oy))
        off = np.nonzero(np.abs(h - oz) > 1e-3)[0]
        assert off.size, name
        last_off[name] = xs[off[-1]]
    assert max(last_off.values()) <= cur.promote_distance_m + 1e-6, last_off
    assert max(last_off.values()) >= cur.promote_distance_m - 0.5, last_off


def test_bad_promotion_distance_and_initial_level_are_refused(terrain):
    with pytest.raises(ValueError, match="promote_distance_m"):
        LaneCurriculum(terrain, 4, cfg=CurriculumConfig(promote_distance_m=0.0))
    with pytest.raises(ValueError, match="init_max_level"):
        LaneCurriculum(terrain, 4, cfg=CurriculumConfig(init_max_level=terrain.config.num_levels))
    cur = LaneCurriculum(terrain, 200, cfg=CurriculumConfig(init_max_level=5), seed=1)
    assert set(cur.env_level.tolist()) == set(range(6))  # legged_gym's spread start


def test_masked_update_touches_only_reset_envs(terrain):
    a = LaneCurriculum(terrain, N, seed=5)
    b = LaneCurriculum(terrain, N, seed=5)
    a.env_level[:] = 4
    b.env_level[:] = 4
    reset = torch.zeros(N, dtype=torch.bool)
    reset[::3] = True
    d = torch.linspace(0.0, 2.0 * a.promote_distance_m, N)  # down, stay and up
    c = torch.full((N,), 1.5 * a.promote_distance_m)
    a.update_masked(reset, fwd(d), c)
    ids = torch.nonzero(reset).squeeze(1)
    b.update(ids, fwd(d[ids]), c[ids])
    assert torch.equal(a.env_level, b.env_level)
    assert torch.all(a.env_level[~reset] == 4) and len(set(a.env_level[reset].tolist())) == 3  # 3, 4 and 5
    moved = a.env_level[reset] - 4
    assert a.promoted_share.item() == pytest.approx((moved > 0).float().mean().item())
    assert a.demoted_share.item() == pytest.approx((moved < 0).float().mean().item())
    a.update_masked(torch.zeros(N, dtype=torch.bool), fwd(d), c)  # no reset: the shares are kept
    assert a.promoted_share.item() == pytest.approx((moved > 0).float().mean().item())


def test_demoted_share_counts_level_zero_failures(terrain):
    """On level 0 a demotion cannot lower the level, but the episode still fell short of its command:
    the logged share counts it (while every env sits on level 0 it is the only sign of progress)."""
    cur = LaneCurriculum(terrain, 4, seed=1)
    cur.env_level[:] = torch.tensor([0, 0, 2, 2])
    c = torch.full((4,), 2.0 * cur.promote_distance_m)
    short = torch.zeros(4)  # none of them moved
    cur.update_masked(torch.ones(4, dtype=torch.bool), fwd(short), c)
    assert cur.env_level.tolist() == [0, 0, 1, 1]
    assert cur.demoted_share.item() == pytest.approx(1.0) and cur.promoted_share.item() == 0.0


def test_top_level_wrap_takes_its_level_from_the_given_draws(terrain):
    cur = LaneCurriculum(terrain, 4, seed=0)
    top = cur.num_levels - 1
    cur.env_level[:] = top
    u = torch.tensor([0.0, 0.2, 0.55, 0.9999])  # uniform [0, 1) draws -> floor(u * levels)
    cur.update(torch.arange(4), fwd([20.0] * 4), torch.full((4,), 20.0), wrap_u=u)
    expected = [int(x * cur.num_levels) for x in u.tolist()]
    assert cur.env_level.tolist() == expected and max(expected) == top


def test_type_ids_follow_the_course_types(terrain):
    from terrains.config import TYPE_ID

    cur = LaneCurriculum(terrain, N)
    expected = torch.as_tensor([TYPE_ID[t] for t in ("flat", "gap", "hurdle")])[cur.env_type]
    assert torch.equal(cur.env_type_id, expected)
    assert torch.equal(torch.as_tensor(terrain.lanes.type_id)[cur.env_lane], cur.env_type_id)


def test_commanded_distance_is_capped_at_the_lane_length(terrain):
    cur = LaneCurriculum(terrain, N, seed=0)
    cur.env_level[:] = 3
    lane_ahead = terrain.config.lane_course_length_m - 0.5 * terrain.config.spawn_length_m
    # commanded 7 m/s for 20 s = 140 m, but the lane ends: 60 % of the lane (sideways, so no promotion)
    # is more than half the capped command, so no demotion either
    cur.update(torch.tensor([0]), torch.tensor([[0.0, 0.6 * lane_ahead]]), torch.tensor([140.0]))
    assert cur.env_level[0].item() == 3
    cur.update(torch.tensor([0]), torch.tensor([[0.0, 0.4 * lane_ahead]]), torch.tensor([140.0]))
    assert cur.env_level[0].item() == 2


def test_top_level_wraps_to_random_levels(terrain):
    cur = LaneCurriculum(terrain, N, seed=0)
    top = terrain.config.num_levels - 1
    cur.env_level[:] = top
    origins = cur.update(torch.arange(N), fwd([30.0] * N), torch.full((N,), 30.0))
    new = cur.env_level
    assert new.min() >= 0 and new.max() <= top
    assert len(set(new.tolist())) >= 6  # spread over the levels, not stuck at the top
    lanes = cur.env_lane
    assert torch.allclose(origins, torch.as_tensor(terrain.lane_origins)[lanes])
    assert torch.equal(torch.as_tensor(terrain.lanes.level)[lanes], new)


def test_state_round_trip_reproduces_future_updates(terrain):
    torch.manual_seed(0)
    a = LaneCurriculum(terrain, N, seed=3)
    top = terrain.config.num_levels - 1

    def churn(cur, steps):
        out = []
        g = torch.Generator().manual_seed(11)
        for _ in range(steps):
            ids = torch.randperm(N, generator=g)[:20]
            cur.env_level[ids[:5]] = top  # force some wraps so the generator state matters
            d = torch.rand(20, generator=g) * 30.0
            cur.update(ids, fwd(d), torch.full((20,), 25.0))
            out.append(cur.env_level.clone())
        return out

    churn(a, 5)
    state = a.state_dict()
    future_a = churn(a, 5)
    b = LaneCurriculum(terrain, N, seed=99)  # different seed and initial levels
    b.load_state_dict(state)
    future_b = churn(b, 5)
    for x, y in zip(future_a, future_b):
        assert torch.equal(x, y)
    with pytest.raises(ValueError):
        LaneCurriculum(terrain, N + 1).load_state_dict(state)


def test_a_fixed_level_holds_every_env_on_it_even_on_a_one_level_course():
    """Evaluation lanes: a course built with only level 7 is accepted when the curriculum is pinned to it;
    envs stay there whatever they travel, and spawn on lanes of that level."""
    course = generate_terrain(TerrainConfig(types=("gap", "hurdle"), levels=(7,), replicas=2, lane_width_m=1.0,
                                            num_sections=2), device="cpu")
    with pytest.raises(ValueError, match="every level"):
        LaneCurriculum(course, 8)
    with pytest.raises(ValueError, match="fixed_level 3"):
        LaneCurriculum(course, 8, cfg=CurriculumConfig(fixed_level=3))
    cur = LaneCurriculum(course, 8, cfg=CurriculumConfig(fixed_level=7))
    assert cur.env_level.tolist() == [7] * 8
    before = cur.origins().clone()
    cur.update_masked(torch.ones(8, dtype=torch.bool), fwd([100.0] * 8), torch.full((8,), 20.0))
    cur.update(torch.arange(8), fwd([0.0] * 8), torch.full((8,), 20.0))
    assert cur.env_level.tolist() == [7] * 8 and torch.equal(cur.origins(), before)
    lanes = cur.env_lane
    assert (lanes >= 0).all() and set(torch.as_tensor(course.lanes.level)[lanes].tolist()) == {7}
    assert set(cur.env_replica.tolist()) == {0, 1}


def test_init_level_shares_deal_each_types_envs_in_proportion(terrain):
    """A warm start's levels: per type, the envs get the levels in the given proportions (largest
    remainders, counted here in numpy), a level of share 0 gets none, and the order is the generator's."""
    shares = [[0.0] * terrain.config.num_levels for _ in range(3)]
    shares[0][0], shares[0][1] = 1.0, 1.0  # flat: half on 0, half on 1
    shares[1][5], shares[1][7], shares[1][9] = 0.5, 0.3, 0.2  # gap: 5 / 7 / 9
    shares[2][11] = 4.0  # hurdle: all on the top level (shares need not sum to 1)
    cfg = CurriculumConfig(init_level_shares=tuple(map(tuple, shares)))
    cur = LaneCurriculum(terrain, 61, cfg=cfg, seed=3)
    types, levels = cur.env_type.numpy(), cur.env_level.numpy()
    for t in range(3):
        n = int((types == t).sum())
        w = np.asarray(shares[t]) / sum(shares[t]) * n
        want = np.floor(w).astype(int)
        want[np.argsort(-(w - want), kind="stable")[: n - want.sum()]] += 1
        assert np.bincount(levels[types == t], minlength=terrain.config.num_levels).tolist() == want.tolist(), t
    again = LaneCurriculum(terrain, 61, cfg=cfg, seed=3)
    other = LaneCurriculum(terrain, 61, cfg=cfg, seed=4)
    assert torch.equal(again.env_level, cur.env_level) and not torch.equal(other.env_level, cur.env_level)
    # lanes follow the levels
    assert torch.equal(torch.as_tensor(terrain.lanes.level)[cur.env_lane], cur.env_level)


def test_bad_init_level_shares_are_refused(terrain):
    n = terrain.config.num_levels
    for shares, match in ((((1.0,) * n,) * 2, "3 types x"), (((1.0,) * (n - 1),) * 3, "3 types x"),
                          (((-1.0,) + (1.0,) * (n - 1),) * 3, ">= 0"), (((0.0,) * n,) * 3, "positive sum")):
        with pytest.raises(ValueError, match=match):
            LaneCurriculum(terrain, 4, cfg=CurriculumConfig(init_level_shares=shares))
    with pytest.raises(ValueError, match="exclude each other"):
        LaneCurriculum(terrain, 4, cfg=CurriculumConfig(init_level_shares=((1.0,) * n,) * 3, fixed_level=2))
