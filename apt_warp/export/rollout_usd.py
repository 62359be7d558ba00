"""A policy rollout as a USD stage (usd-core): the course mesh and every robot link, time-sampled.

Stage layout (Z up, metres, one time code per policy step: ``timeCodesPerSecond`` = 1 / policy dt)::

    /World                                 default prim
      terrain                              UsdGeom.Mesh of the heightfield (terrain_usd.add_terrain_mesh)
      ground                               or, on the flat plane, one quad under the robots' paths
      robots/env_000                       Xform, static translate = display offset (zero on a course)
        apt_warp:gait                      int, time-sampled: 0 trot, 1 bound
        base, FL_hip, FL_thigh, ...        Xform per link: translate (double3) + orient (quatf) at every
                                           time code, the link's world pose in the simulator
          <shape>                          Cube / Cylinder / Capsule / Sphere of the robot's visual geometry

Frame 0 is the state after the env's reset, frame k the state after policy step k. The trunk's
``displayColor`` shows the gait that drives the robot into each frame (trot blue, bound red, as in
the paper's figures); colours are sampled only where the gait changes (plus the frame before, so
the change is a step, not a fade). We write the stage with usd-core directly rather than Newton's
``ViewerUSD``, which draws shapes through PointInstancers (no per-link prims or per-robot colours).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

GAIT_COLORS: dict[int, tuple[float, float, float]] = {0: (0.15, 0.35, 0.90), 1: (0.90, 0.15, 0.15)}  # trot, bound
FOOT_COLOR = (0.12, 0.12, 0.12)
FLAT_SPACING_M = 1.0  # display offset between robots along y on the flat plane (all spawn at the origin)


def _leaf(label: str) -> str:
    return label.rsplit("/", 1)[-1]


def robot_shapes(model, num_worlds: int) -> list[dict]:
    """Visual geometry of world 0: every visible shape plus the (collision-only) foot spheres.

    Each entry: ``name``, ``body`` (link index inside a world), ``type`` (newton.GeoType),
    ``scale`` (Newton's shape scale), ``xform`` (7: position, quaternion xyzw; in the link frame),
    ``color`` (rgb).
    """
    import newton

    bodies = model.body_count // num_worlds
    worlds, flags = model.shape_world.numpy(), model.shape_flags.numpy()
    body, kind = model.shape_body.numpy(), model.shape_type.numpy()
    scale, xform, color = model.shape_scale.numpy(), model.shape_transform.numpy(), model.shape_color.numpy()
    shapes, kinds = [], {int(newton.GeoType.BOX), int(newton.GeoType.SPHERE), int(newton.GeoType.CAPSULE),
                         int(newton.GeoType.CYLINDER)}
    for i, label in enumerate(model.shape_label):
        name = _leaf(label)
        visible = bool(flags[i] & int(newton.ShapeFlags.VISIBLE))
        foot = name.endswith("_foot")
        if worlds[i] != 0 or not (visible or foot) or int(kind[i]) not in kinds:
            continue
        shapes.append({"name": name, "body": int(body[i]) % bodies, "type": int(kind[i]),
                       "scale": scale[i].astype(float), "xform": xform[i].astype(float),
                       "color": FOOT_COLOR if foot and not visible else tuple(float(c) for c in color[i][:3])})
    return shapes


class RolloutUsdWriter:
    """Collects frames of ``body_q`` and gait ids and writes them as a USD stage (see the module doc).

    ``model``: the Newton model (N replicated worlds); ``fps``: time codes per second (the policy rate);
    ``terrain``: a ``terrains.terrain.Terrain`` or None for the flat plane; ``world_offsets`` [N, 3]
    static display offsets (default: none on a course, ``FLAT_SPACING_M`` along y on the plane).
    The file type follows the suffix: ``.usda`` text, ``.usdc``/``.usd`` binary.
    """

    def __init__(self, path: str | Path, model, num_worlds: int, fps: float, terrain=None, terrain_stride: int = 1,
                 world_offsets: np.ndarray | None = None, trunk_link: str = "base") -> None:
        from pxr import Sdf, Usd, UsdGeom

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            self.path.unlink()
        layer = Sdf.Layer.Find(str(self.path.resolve()))
        if layer is not None:  # re-export in one process: reuse and clear the cached layer
            layer.Clear()
            self.stage = Usd.Stage.Open(layer)
        else:
            self.stage = Usd.Stage.CreateNew(str(self.path))
        self.num_worlds = n = int(num_worlds)
        self.bodies = model.body_count // n
        self.fps = float(fps)
        self.link_names = [_leaf(lbl) for lbl in model.body_label[: self.bodies]]
        if world_offsets is None:
            world_offsets = np.zeros((n, 3))
            if terrain is None:
                world_offsets[:, 1] = FLAT_SPACING_M * (np.arange(n) - 0.5 * (n - 1))
        self.world_offsets = np.asarray(world_offsets, dtype=float).reshape(n, 3)
        self.terrain = terrain

        st = self.stage
        UsdGeom.SetStageUpAxis(st, UsdGeom.Tokens.z)
        UsdGeom.SetStageMetersPerUnit(st, 1.0)
        st.SetTimeCodesPerSecond(self.fps)
        st.SetFramesPerSecond(self.fps)
        st.SetStartTimeCode(0)
        world = UsdGeom.Xform.Define(st, "/World")
        st.SetDefaultPrim(world.GetPrim())
        if terrain is not None:
            from apt_warp.export.terrain_usd import add_terrain_mesh

            add_terrain_mesh(st, terrain, "/World/terrain", terrain_stride)
        UsdGeom.Scope.Define(st, "/World/robots")

        shapes = robot_shapes(model, n)
        trunk = self.link_names.index(trunk_link)
        self._ops: list[list[tuple]] = []  # [world][link] -> (translate op, orient op)
        self._trunk_color = []  # per world: displayColor primvars of the trunk's shapes
        self._gait_attr = []
        for w in range(n):
            root = UsdGeom.Xform.Define(st, f"/World/robots/env_{w:03d}")
            root.AddTranslateOp().Set(tuple(float(v) for v in self.world_offsets[w]))
            self._gait_attr.append(root.GetPrim().CreateAttribute("apt_warp:gait", Sdf.ValueTypeNames.Int))
            links, trunk_colors = [], []
            for b, name in enumerate(self.link_names):
                link = UsdGeom.Xform.Define(st, f"/World/robots/env_{w:03d}/{name}")
                links.append((link.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble), link.AddOrientOp()))
                for s in (s for s in shapes if s["body"] == b):
                    prim = self._define_shape(f"{link.GetPath()}/{s['name']}", s)
                    color = prim.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant)
                    color.Set([s["color"]])
                    if b == trunk:
                        trunk_colors.append(color)
            self._ops.append(links)
            self._trunk_color.append(trunk_colors)
        self.num_frames = 0
        self._last_gait = np.full(n, -1)
        self._base_xy: list[np.ndarray] = []

    def _define_shape(self, path: str, s: dict):
        import newton
        from pxr import Gf, UsdGeom

        st, sc = self.stage, s["scale"]
        t = s["type"]
        if t == int(newton.GeoType.BOX):
            prim = UsdGeom.Cube.Define(st, path)
            prim.CreateSizeAttr(2.0)
            scale = Gf.Vec3f(*map(float, sc[:3]))  # half extents
        elif t == int(newton.GeoType.SPHERE):
            prim = UsdGeom.Sphere.Define(st, path)
            prim.CreateRadiusAttr(float(sc[0]))
            scale = None
        elif t == int(newton.GeoType.CAPSULE):  # Newton: radius, half height of the cylinder part, along z
            prim = UsdGeom.Capsule.Define(st, path)
            prim.CreateRadiusAttr(float(sc[0]))
            prim.CreateHeightAttr(2.0 * float(sc[1]))
            prim.CreateAxisAttr(UsdGeom.Tokens.z)
            scale = None
        else:  # cylinder: radius, half height, along z
            prim = UsdGeom.Cylinder.Define(st, path)
            prim.CreateRadiusAttr(float(sc[0]))
            prim.CreateHeightAttr(2.0 * float(sc[1]))
            prim.CreateAxisAttr(UsdGeom.Tokens.z)
            scale = None
        p, q = s["xform"][:3], s["xform"][3:]
        prim.AddTranslateOp().Set(Gf.Vec3d(*map(float, p)))
        prim.AddOrientOp().Set(Gf.Quatf(float(q[3]), float(q[0]), float(q[1]), float(q[2])))
        if scale is not None:
            prim.AddScaleOp().Set(scale)
        return prim

    def add_frame(self, body_q: np.ndarray, gait: np.ndarray) -> int:
        """Record one frame. ``body_q`` [N * links, 7] world poses (position [m], quaternion xyzw) in
        Newton's body order; ``gait`` [N] int (0 trot, 1 bound). Returns the frame's time code."""
        from pxr import Gf, Sdf

        k = self.num_frames
        body_q = np.asarray(body_q, dtype=np.float64).reshape(self.num_worlds, self.bodies, 7)
        gait = np.asarray(gait).astype(np.int64).reshape(self.num_worlds)
        with Sdf.ChangeBlock():
            for w in range(self.num_worlds):
                for (translate, orient), pose in zip(self._ops[w], body_q[w]):
                    translate.Set(Gf.Vec3d(*pose[:3]), k)
                    orient.Set(Gf.Quatf(float(pose[6]), float(pose[3]), float(pose[4]), float(pose[5])), k)
                g = int(gait[w])
                if g != self._last_gait[w]:
                    color = [GAIT_COLORS.get(g, GAIT_COLORS[0])]
                    for primvar in self._trunk_color[w]:
                        if k > 0:  # hold the previous colour up to the frame before the change
                            primvar.Set([GAIT_COLORS.get(int(self._last_gait[w]), GAIT_COLORS[0])], k - 1)
                        primvar.Set(color, k)
                    self._gait_attr[w].Set(g, k)
                    self._last_gait[w] = g
        self._base_xy.append(body_q[:, 0, :2] + self.world_offsets[:, :2])
        self.num_frames += 1
        return k

    def close(self) -> Path:
        """Set the time range, add the ground quad on the plane, save; returns the path."""
        from pxr import Gf, UsdGeom, Vt

        if self.num_frames == 0:
            raise ValueError("no frames recorded")
        st = self.stage
        st.SetEndTimeCode(self.num_frames - 1)
        if self.terrain is None:
            xy = np.concatenate(self._base_xy)
            lo, hi = xy.min(axis=0) - 2.0, xy.max(axis=0) + 2.0
            ground = UsdGeom.Mesh.Define(st, "/World/ground")
            pts = [(lo[0], lo[1], 0.0), (hi[0], lo[1], 0.0), (hi[0], hi[1], 0.0), (lo[0], hi[1], 0.0)]
            ground.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, p)) for p in pts]))
            ground.CreateFaceVertexCountsAttr([4])
            ground.CreateFaceVertexIndicesAttr([0, 1, 2, 3])
            ground.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, pts[0])), Gf.Vec3f(*map(float, pts[2]))]))
            ground.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant).Set([(0.72, 0.72, 0.66)])
        st.GetRootLayer().Save()
        return self.path


def auto_terrain_stride(terrain, max_vertices: int = 250_000) -> int:
    """Smallest stride whose mesh has at most ``max_vertices`` vertices (keeps stages small)."""
    rows, cols = terrain.heights_np.shape
    stride = 1
    while ((rows - 1) // stride + 1) * ((cols - 1) // stride + 1) > max_vertices:
        stride += 1
    return stride


def actor_policy(actor):
    """``obs -> action`` of an actor ``(policy, extero) -> action_mean`` (:class:`AptActorExport`)."""
    return lambda obs: actor(obs["policy"], obs["extero"])


def record_rollout(env, policy, seconds: float, path: str | Path, terrain_stride: int | None = None) -> dict:
    """Run ``policy`` (``obs -> action``, deterministic; :func:`actor_policy`, or the student's
    :class:`apt_warp.rl.distill.StudentPolicy`, whose ``reset(dones)`` is called after every step) on
    ``env`` for ``seconds`` and write every policy step to ``path``. Returns a summary (frames, resets,
    bound fraction, stride).

    ``env`` is an :class:`apt_warp.env.AptEnv` (its ``sim``, ``terrain``, ``b.psi``); the env is used
    as it is, so resets of fallen robots show up as jumps (``resets`` counts them).
    """
    import torch

    sim = env.sim
    fps = 1.0 / env.cfg.policy_dt_s
    steps = int(round(seconds * fps))
    if steps < 1:
        raise ValueError(f"--seconds {seconds} is less than one policy step ({env.cfg.policy_dt_s} s)")
    stride = terrain_stride
    if env.terrain is not None and stride is None:
        stride = auto_terrain_stride(env.terrain)
    writer = RolloutUsdWriter(path, sim.model, env.num_envs, fps, terrain=env.terrain, terrain_stride=stride or 1)
    obs = env.get_observations()
    frames, gaits, resets = [sim.state_0.body_q.numpy().copy()], [], 0
    with torch.no_grad():
        for _ in range(steps):
            action = policy(obs)
            obs, _, done, _ = env.step(action)
            if hasattr(policy, "reset"):
                policy.reset(done)
            frames.append(sim.state_0.body_q.numpy().copy())
            gaits.append(env.b.psi.detach().cpu().numpy().astype(np.int64).copy())
            resets += int(done.sum())
    gaits = [gaits[0], *gaits]  # frame 0 takes the gait of the first step
    for q, g in zip(frames, gaits):
        writer.add_frame(q, g)
    writer.close()
    psi = np.stack(gaits[1:])
    return {"path": str(path), "frames": len(frames), "steps": steps, "fps": fps, "resets": resets,
            "bound_fraction": float(psi.mean()), "terrain_stride": stride, "num_envs": env.num_envs}
