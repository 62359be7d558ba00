"""Lane curriculum: promotion, demotion, clamping, top-level wrap, spawn origins, checkpoint round trip."""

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


def test_type_weights_deal_envs_in_proportion(terrain):
    cur = LaneCurriculum(terrain, 60, cfg=CurriculumConfig(type_weights=(1.0, 2.0, 3.0)))
    assert torch.bincount(cur.env_type).tolist() == [10, 20, 30]


def test_promote_demote_stay_and_clamp(terrain):
    cur = LaneCurriculum(terrain, N, seed=0)
    cur.env_level[:] = 5
    ids = torch.arange(6)
    c = torch.tensor([20.0, 20.0, 20.0, 20.0, 0.0, 4.0])
    d = torch.tensor([17.0, 5.0, 12.0, 16.0, 0.0, 4.0])  # 0.85c up, 0.25c down, 0.6c stay, 0.8c up, idle, short
    cur.update(ids, d, c)
    # the last env walked all it was asked to, but 4 m is less than one 8 m obstacle section: no promotion
    assert cur.env_level[:6].tolist() == [6, 4, 5, 6, 5, 5]
    cur.env_level[:] = 0
    cur.update(torch.arange(2), torch.tensor([0.0, 0.0]), torch.tensor([20.0, 20.0]))
    assert cur.env_level[:2].tolist() == [0, 0]  # no level below 0


def test_masked_update_touches_only_reset_envs(terrain):
    a = LaneCurriculum(terrain, N, seed=5)
    b = LaneCurriculum(terrain, N, seed=5)
    a.env_level[:] = 4
    b.env_level[:] = 4
    reset = torch.zeros(N, dtype=torch.bool)
    reset[::3] = True
    d = torch.linspace(0.0, 20.0, N)
    c = torch.full((N,), 20.0)
    a.update_masked(reset, d, c)
    ids = torch.nonzero(reset).squeeze(1)
    b.update(ids, d[ids], c[ids])
    assert torch.equal(a.env_level, b.env_level)
    assert torch.all(a.env_level[~reset] == 4) and len(set(a.env_level[reset].tolist())) == 3  # 3, 4 and 5


def test_top_level_wrap_takes_its_level_from_the_given_draws(terrain):
    cur = LaneCurriculum(terrain, 4, seed=0)
    top = cur.num_levels - 1
    cur.env_level[:] = top
    u = torch.tensor([0.0, 0.2, 0.55, 0.9999])  # uniform [0, 1) draws -> floor(u * levels)
    cur.update(torch.arange(4), torch.full((4,), 20.0), torch.full((4,), 20.0), wrap_u=u)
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
    # commanded 7 m/s for 20 s = 140 m, but the lane ends: reaching 85 % of the lane counts as success
    cur.update(torch.tensor([0]), torch.tensor([0.85 * lane_ahead]), torch.tensor([140.0]))
    assert cur.env_level[0].item() == 4


def test_top_level_wraps_to_random_levels(terrain):
    cur = LaneCurriculum(terrain, N, seed=0)
    top = terrain.config.num_levels - 1
    cur.env_level[:] = top
    origins = cur.update(torch.arange(N), torch.full((N,), 30.0), torch.full((N,), 30.0))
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
            cur.update(ids, d, torch.full((20,), 25.0))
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
    cur.update_masked(torch.ones(8, dtype=torch.bool), torch.full((8,), 100.0), torch.full((8,), 20.0))
    cur.update(torch.arange(8), torch.zeros(8), torch.full((8,), 20.0))
    assert cur.env_level.tolist() == [7] * 8 and torch.equal(cur.origins(), before)
    lanes = cur.env_lane
    assert (lanes >= 0).all() and set(torch.as_tensor(course.lanes.level)[lanes].tolist()) == {7}
    assert set(cur.env_replica.tolist()) == {0, 1}
