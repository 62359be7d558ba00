"""Configuration of the Newton simulation layer (SPEC sections 2-3)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class SimConfig:
    num_worlds: int = 16
    device: str = "cpu"
    physics_dt_s: float = 0.0025  # 400 Hz physics (SPEC 2)
    decimation: int = 4  # physics substeps per policy step: 100 Hz policy (SPEC 2)
    kp_Nm_per_rad: float = 80.0  # PD gain (SPEC 3, paper Methods)
    kd_Nms_per_rad: float = 2.0
    a_scale_rad: float = 0.2  # auxiliary-action scale
    # The motors' torque-speed envelope in the PD kernel: peak torque up to the corner speed (the MJCF's
    # max_speed_rad_s, 30/30/25 rad/s for HAA/HFE/KFE), then linearly down to zero at its
    # no_load_speed_rad_s (45/45/37.5 rad/s); braking keeps the peak. Shin et al. 2023 (arXiv
    # 2312.17507) train HOUND inside such an operating region; the corner and no-load numbers are our
    # assumption (docs/robot.md). Off: the peak torque at any joint speed (the behaviour before it).
    motor_speed_envelope: bool = True
    # MuJoCo-Warp buffers are per world and filled in world order: too small and the last worlds
    # get no contacts (SPEC 11). Plane contact: 4 feet + a few body geoms; heightfields need more.
    nconmax: int = 32
    njmax: int = 96
    solver_iterations: int = 20  # MuJoCo default 100: our contact scenes converge far earlier
    ls_iterations: int = 10
    contact_sensing: bool = True  # per-foot contact force through SensorContact
    use_cuda_graph: bool = True  # Warp 1.19 also captures on the CPU (SPEC 11)
    # MuJoCo-Warp prints a line per geom pair and substep whose contacts overflow (a trunk lying on
    # a 5 cm heightfield does: 50 prisms per pair at most) or whose line search hits its limit;
    # at thousands of worlds that is megabytes of log (and printf traffic on the GPU). Off: the
    # same events are counted per world instead (QuadrupedSim.overflow_mask, Env/solver_overflow_fraction).
    print_solver_warnings: bool = False
    # Trunk box and thigh capsules collide with the ground too. Off: only the four feet do. Every
    # colliding geom costs its heightfield prisms at every substep (the trunk and thighs cost a
    # third of a course step on the CPU), and the env ends an episode as soon as either touches
    # the terrain, which it measures geometrically (kernels/body_clearance.py) in both settings. The
    # shank capsules never collide (hound.xml class "clearance"): only that geometric check sees them.
    body_ground_contacts: bool = False
    # Who finds the feet's contacts with the ground: "warp" (kernels/foot_contacts.py, the closest
    # point of each triangle under a foot sphere, handed to MuJoCo-Warp as Newton contacts) or
    # "mujoco" (MuJoCo-Warp's own collision: analytic on a plane, GJK/EPA per heightfield prism).
    # "warp" collides the feet alone, so it needs body_ground_contacts off.
    ground_contacts: str = "warp"
    spawn_height_m: float | None = None  # None: the MJCF standing height
    # Newton's triangle mesh of a terrain heightfield, which only Newton's own collision pipeline, ray
    # casts and picking query: off, the model holds a 2 x 2 stand-in (terrains/newton_terrain.py,
    # coarse_heightfield_meshes; the paper course's full mesh is 99 M triangles). Physics is the same.
    heightfield_mesh: bool = False

    def __post_init__(self) -> None:
        if self.num_worlds <= 0:
            raise ValueError(f"num_worlds must be positive, got {self.num_worlds}")
        if self.decimation <= 0:
            raise ValueError(f"decimation must be positive, got {self.decimation}")
        if self.physics_dt_s <= 0.0:
            raise ValueError(f"physics_dt_s must be positive, got {self.physics_dt_s}")
        if self.ground_contacts not in ("warp", "mujoco"):
            raise ValueError(f"ground_contacts must be 'warp' or 'mujoco', got {self.ground_contacts!r}")
        if self.ground_contacts == "warp" and self.body_ground_contacts:
            raise ValueError("body_ground_contacts needs ground_contacts='mujoco': the Warp ground contacts "
                             "collide the foot spheres only")

    @property
    def policy_dt_s(self) -> float:
        return self.physics_dt_s * self.decimation
