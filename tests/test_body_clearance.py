"""Trunk, thigh and shank clearance above the terrain (kernels/body_clearance.py) against closed forms on
flat ground and at a wall, plain-MuJoCo poses on a hurdle lane and on flat ground, the env's use of it
for terminations, and the feet-only collision setting (SimConfig.body_ground_contacts=False): the
trunk then goes through the ground."""

import math

import numpy as np
import pytest
import torch
import warp as wp

from kernels.body_clearance import NUM_PARTS, PART_NAMES, SHANK_PARTS, THIGH_PARTS, BodyClearance
from kernels.height_samples import height_grid
from robots.hound import LEGS, NUM_LEGS, SHANK_BODY_NAMES, THIGH_BODY_NAMES, load_robot_spec

wp.config.quiet = True
RES = 0.05
SPEC = load_robot_spec()
HX, HY, HZ = SPEC.trunk_box_half_m
(P0, P1), R = SPEC.thigh_capsule_m, SPEC.thigh_capsule_radius_m
(S0, S1), RS = SPEC.shank_capsule_m, SPEC.shank_capsule_radius_m
FAR_AWAY = [((-3.0, 0.0, 2.0), (0.0, 0.0, 0.0, 1.0))] * NUM_LEGS  # shanks out of the way


def _grid(heights_fn, nx=161, ny=41, x0=-4.0, y0=-1.0):
    x = x0 + RES * np.arange(nx)
    h = np.tile(np.asarray(heights_fn(x), dtype=np.float32), (ny, 1))
    return height_grid(wp.array(h, dtype=wp.float32, device="cpu"), (x0, y0), RES)


def _quat_y(angle):  # xyzw, rotation about y
    return [0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2)]


def _clearance(grid, poses):
    """poses: per world, 9 transforms (p, q xyzw): base, the 4 thighs, the 4 shanks (5: shanks far away)."""
    w = len(poses)
    poses = [pose if len(pose) == NUM_PARTS else list(pose) + FAR_AWAY for pose in poses]
    body_q = wp.array([wp.transform(wp.vec3(*p), wp.quat(*q)) for pose in poses for p, q in pose],
                      dtype=wp.transform, device="cpu")
    out = wp.zeros((w, NUM_PARTS), dtype=wp.float32, device="cpu")
    BodyClearance(SPEC, list(range(NUM_PARTS)), device="cpu").launch(grid, body_q, NUM_PARTS, out)
    return out.numpy()


@pytest.mark.parametrize("pitch", [0.0, 0.3, -0.5])
def test_flat_ground_matches_the_lowest_corner_and_capsule_end(pitch):
    ground, z = 0.12, 0.6
    thigh = [((0.0, 0.0, 0.5), _quat_y(a)) for a in (0.0, 0.4, -0.7, 1.2)]
    shank = [((0.1, 0.0, 0.4), _quat_y(a)) for a in (-0.4, 0.9, -2.0, 2.8)]
    c = _clearance(_grid(lambda x: np.full_like(x, ground)), [[((0.3, 0.1, z), _quat_y(pitch))] + thigh + shank])[0]
    # lowest corner of a box pitched by theta: hx |sin| + hz cos below its centre
    assert c[0] == pytest.approx(z - HX * abs(math.sin(pitch)) - HZ * math.cos(pitch) - ground, abs=1e-5)
    for k, (body, ends, radius) in enumerate([(thigh, (P0, P1), R), (shank, (S0, S1), RS)]):
        for leg, ((_, _, z0), q) in enumerate(body):
            a = 2 * math.atan2(q[1], q[3])
            ends_z = [z0 + p[2] * math.cos(a) - p[0] * math.sin(a) for p in ends]  # rotate (x, z) about y
            assert c[1 + k * NUM_LEGS + leg] == pytest.approx(min(ends_z) - radius - ground, abs=1e-5)


def test_a_wall_under_the_front_of_the_trunk_makes_it_negative():
    wall_x, wall_h, bottom = 0.5, 0.4, 0.3  # box front 0.1 m into a 0.4 m wall, bottom at 0.3 m
    grid = _grid(lambda x: np.where(x >= wall_x - 1e-9, wall_h, 0.0))
    high = [((-3.0, 0.0, 2.0), _quat_y(0.0))] * 4  # thighs far above the ground
    c = _clearance(grid, [[((wall_x + 0.1 - HX, 0.0, bottom + HZ), _quat_y(0.0))] + high,
                          [((wall_x - 0.1 - HX, 0.0, bottom + HZ), _quat_y(0.0))] + high])
    assert c[0, 0] == pytest.approx(bottom - wall_h, abs=1e-5)  # inside the wall
    assert c[1, 0] == pytest.approx(bottom, abs=1e-5)  # 0.1 m short of it: only the floor below
    assert (c[:, 1:] > 1.0).all()


def test_inactive_worlds_keep_their_rows():
    """``active`` limits the launch (a reset re-measures only its worlds): the others' rows are untouched."""
    ground, z = 0.12, 0.6
    pose = [((0.3, 0.1, z), _quat_y(0.0))] + [((0.0, 0.0, 0.5), _quat_y(0.0))] * 8
    body_q = wp.array([wp.transform(wp.vec3(*p), wp.quat(*q)) for _ in range(3) for p, q in pose],
                      dtype=wp.transform, device="cpu")
    out = wp.array(np.full((3, NUM_PARTS), 7.0, dtype=np.float32), device="cpu")
    active = wp.array([False, True, False], dtype=wp.bool, device="cpu")
    BodyClearance(SPEC, list(range(NUM_PARTS)), device="cpu").launch(
        _grid(lambda x: np.full_like(x, ground)), body_q, NUM_PARTS, out, active)
    c = out.numpy()
    assert c[1, 0] == pytest.approx(z - HZ - ground, abs=1e-5)
    assert np.all(c[[0, 2]] == 7.0)


def _mujoco_poses(qpos_rows):
    """Plain-MuJoCo forward kinematics of hound.xml: per row of qpos, the world poses (p, q xyzw) of the base,
    the thighs and the shanks, in the clearance kernel's part order."""
    import mujoco

    m = mujoco.MjModel.from_xml_path(str(SPEC.mjcf_path))
    d = mujoco.MjData(m)
    ids = [m.body(name).id for name in ("base",) + THIGH_BODY_NAMES + SHANK_BODY_NAMES]
    poses = []
    for qpos in qpos_rows:
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        poses.append([(tuple(d.xpos[b]), tuple(np.roll(d.xquat[b], -1))) for b in ids])  # wxyz -> xyzw
    return poses


def _dense_reference(poses, height_fn):
    """Numpy: min over 200 points of each capsule axis of (height - radius - terrain height), per leg part."""
    out = []
    for pose in poses:
        row = []
        for k, (ends, radius) in enumerate([((P0, P1), R), ((S0, S1), RS)]):
            for leg in range(NUM_LEGS):
                p, q = pose[1 + k * NUM_LEGS + leg]
                rot = _rot(q)
                t = np.linspace(0.0, 1.0, 200)[:, None]
                pts = np.asarray(p) + (np.asarray(ends[0]) + t * (np.asarray(ends[1]) - np.asarray(ends[0]))) @ rot.T
                row.append(float(np.min(pts[:, 2] - radius - height_fn(pts[:, 0], pts[:, 1]))))
        out.append(row)
    return np.array(out)


def test_a_shank_through_a_hurdle_edge_fires_the_leg_collision_rule():
    """Tucked legs (HFE 0.7, KFE -2.7: the shank slopes forward-up from the knee, as when clearing a bar) with
    the front knees 8 cm before a paper level-4 hurdle (0.264 m) and 5 cm below its top: the front shanks
    cut through the top edge while thighs, feet and trunk clear it. The same pose 0.15 m higher clears."""
    from kernels.terminations import TERMINATION_REASONS, termination_kernel, termination_limits
    from apt_warp.env.config import TerminationConfig
    from kernels.height_samples import grid_from_terrain
    from terrains import TerrainConfig, generate_terrain

    t = generate_terrain(TerrainConfig(types=("hurdle",), levels=(5,), roughness=False, num_sections=1,
                                       border_m=1.0), device="cpu")
    y = float(t.lane_center_y(0))
    xs = t.origin_xy[0] + t.resolution_m * np.arange(t.ncol)
    profile = t.height_at(xs, np.full_like(xs, y))
    top = float(profile.max())
    assert top == pytest.approx(0.264, abs=1e-3)
    face_x = float(xs[np.argmax(profile > top - 1e-6)])  # first vertex at the full height

    qpos = np.zeros(19)
    qpos[3] = 1.0  # level base, MuJoCo wxyz
    qpos[7:] = np.tile([0.0, 0.7, -2.7], NUM_LEGS)
    knee0 = _mujoco_poses([qpos])[0][1 + NUM_LEGS][0]  # FL shank origin = FL knee, base at the origin
    qpos[:3] = np.array([face_x - 0.08, y, top - 0.05]) - np.array([knee0[0], 0.0, knee0[2]])
    high = qpos.copy()
    high[2] += 0.15
    poses = _mujoco_poses([qpos, high])
    c = _clearance(grid_from_terrain(t), poses)
    ref = _dense_reference(poses, t.height_at)

    front = [LEGS.index("FL"), LEGS.index("FR")]
    shank = c[:, SHANK_PARTS]
    assert (shank[0, front] < -0.01).all() and (ref[0, NUM_LEGS + np.array(front)] < -0.01).all(), (shank, ref)
    np.testing.assert_allclose(shank[0, front], ref[0, NUM_LEGS + np.array(front)], atol=0.01)
    assert (np.delete(shank[0], front) > 0.0).all() and (c[0, THIGH_PARTS] > 0.0).all() and c[0, 0] > 0.0
    assert (c[1] > 0.0).all() and (ref[1] > 0.0).all()

    # the termination rule: body_clearance fires for the cut pose only
    n = 2
    dev = "cpu"
    joint_q = wp.array(np.tile(np.r_[0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, SPEC.q_default_rad], (n, 1)).astype(np.float32),
                       device=dev)
    term, bad = wp.zeros(n, dtype=wp.bool, device=dev), wp.zeros(n, dtype=wp.bool, device=dev)
    reason, joint = wp.zeros(n, dtype=wp.int32, device=dev), wp.zeros(n, dtype=wp.int32, device=dev)
    part = wp.zeros(n, dtype=wp.int32, device=dev)
    zeros = wp.zeros(n, dtype=wp.float32, device=dev)
    wp.launch(termination_kernel, dim=n,
              inputs=[termination_limits(TerminationConfig()), joint_q, wp.zeros((n, 18), dtype=wp.float32, device=dev),
                      wp.zeros((n, 9), dtype=wp.vec3, device=dev), 4, 5, 4, wp.array(c, dtype=wp.float32, device=dev),
                      zeros, zeros, wp.full(n, 0.5, dtype=wp.float32, device=dev),
                      wp.array(SPEC.q_lower_rad.astype(np.float32), device=dev),
                      wp.array(SPEC.q_upper_rad.astype(np.float32), device=dev)],
              outputs=[term, bad, reason, joint, part], device=dev)
    bit = 1 << TERMINATION_REASONS.index("body_clearance")
    assert reason.numpy().tolist() == [bit, 0] and term.numpy().tolist() == [True, False]
    # it names the front shank deepest in the hurdle, and no part for the pose that clears it
    deepest = PART_NAMES[part.numpy()[0]]
    assert deepest in ("FL_shank", "FR_shank") and part.numpy()[1] == -1
    assert c[0, part.numpy()[0]] == c[0].min()


def test_feet_on_flat_ground_never_fire_the_shank_check():
    """200 stance and swing poses of a trot (HFE 0..1.1, KFE -1.8..-0.5, HAA +-0.2, base pitch and roll
    +-0.25 rad), each lowered until its lowest foot sinks 5 mm into the z = 0 plane: no shank, thigh or
    trunk reaches the ground, and the shank keeps the margin the foot sphere leaves it."""
    rng = np.random.default_rng(7)
    rows = []
    for _ in range(200):
        qpos = np.zeros(19)
        roll, pitch = rng.uniform(-0.25, 0.25, 2)
        qpos[3:7] = [math.cos(pitch / 2) * math.cos(roll / 2), math.cos(pitch / 2) * math.sin(roll / 2),
                     math.sin(pitch / 2) * math.cos(roll / 2), -math.sin(pitch / 2) * math.sin(roll / 2)]
        qpos[7:] = np.stack([rng.uniform(-0.2, 0.2, 4), rng.uniform(0.0, 1.1, 4), rng.uniform(-1.8, -0.5, 4)], 1).ravel()
        rows.append(qpos)
    import mujoco

    m = mujoco.MjModel.from_xml_path(str(SPEC.mjcf_path))
    d = mujoco.MjData(m)
    for qpos in rows:
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        lowest = min(d.geom(f"{leg}_foot").xpos[2] for leg in LEGS) - SPEC.foot_radius_m
        qpos[2] -= lowest + 0.005
    poses = _mujoco_poses(rows)
    c = _clearance(_grid(lambda x: np.zeros_like(x)), poses)
    ref = _dense_reference(poses, lambda x, y: np.zeros_like(x))
    assert (c > 0.0).all(), c.min(axis=0)
    np.testing.assert_allclose(c[:, 1:], ref, atol=2e-3)
    # the closest a shank gets: its end sphere sits above the foot sphere on its axis
    assert c[:, SHANK_PARTS].min() > SPEC.foot_radius_m - RS - 0.005 - 1e-4


def test_env_terminates_on_trunk_or_thigh_clearance_and_measures_it():
    from apt_warp.env import AptEnv, EnvConfig
    from apt_warp.tvae.frozen import FrozenDecoders

    torch.set_num_threads(1)
    cfg = EnvConfig.preset("default", num_envs=2, seed=3)
    env = AptEnv(cfg, decoders=FrozenDecoders.random_init(seed=cfg.seed))
    a = torch.zeros(2, 29)
    _, _, done, _ = env.step(a)
    assert not done.any()  # standing: every part is above the ground
    c = env.b.body_clearance
    base_z = env.sim.base_pos_w[:, 2]
    assert torch.allclose(c[:, 0], base_z - HZ, atol=0.02)  # level trunk on the z = 0 plane
    # thighs and shanks: numpy from the simulator's thigh and shank poses
    body_q = env.sim.state_0.body_q.numpy().reshape(2, env.sim.bodies_per_world, 7)
    for w in range(2):
        for k, b in enumerate(env.sim.part_bodies[1:]):
            p, q = body_q[w, b, :3], body_q[w, b, 3:]
            rot = _rot(q)
            ends, radius = ((P0, P1), R) if k < NUM_LEGS else ((S0, S1), RS)
            ref = min((p + rot @ np.asarray(e))[2] for e in ends) - radius
            assert c[w, 1 + k].item() == pytest.approx(ref, abs=1e-4)
    env.cfg.terminations.body_clearance_m = 5.0  # now every robot is "too low"
    _, _, done, extras = env.step(a)
    assert done.all() and not extras["time_outs"].any()


def _rot(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@pytest.mark.parametrize("body_contacts", [False, True])
def test_feet_only_collision_lets_the_trunk_through(body_contacts):
    from apt_warp.sim import QuadrupedSim
    from apt_warp.sim.config import SimConfig

    sim = QuadrupedSim(SimConfig(num_worlds=1, body_ground_contacts=body_contacts,
                                 ground_contacts="mujoco" if body_contacts else "warp"))
    q, qd = sim.joint_q.clone(), torch.zeros_like(sim.joint_qd)
    q[0, 2] = HZ + 0.01  # upside down, trunk 1 cm above the plane, legs up
    q[0, 3:7] = torch.tensor([1.0, 0.0, 0.0, 0.0])
    sim.reset_worlds(torch.ones(1, dtype=torch.bool), q, qd)
    for _ in range(50):  # 0.5 s
        sim.step()
    z = sim.base_pos_w[0, 2].item()
    if body_contacts:
        assert z == pytest.approx(HZ, abs=0.01)  # resting on its back
    else:
        assert z < 0.0  # nothing holds the trunk: it falls into the ground
