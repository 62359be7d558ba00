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
    # MuJoCo-Warp buffers are per world and filled in world order: too small and the last worlds
    # get no contacts (SPEC 11). Plane contact: 4 feet + a few body geoms; heightfields need more.
    nconmax: int = 32
    njmax: int = 96
    solver_iterations: int = 20  # MuJoCo default 100: our contact scenes converge far earlier
    ls_iterations: int = 10
    contact_sensing: bool = True  # per-foot contact force through SensorContact
    use_cuda_graph: bool = True  # Warp 1.19 also captures on the CPU (SPEC 11)
    spawn_height_m: float | None = None  # None: the MJCF standing height

    def __post_init__(self) -> None:
        if self.num_worlds <= 0:
            raise ValueError(f"num_worlds must be positive, got {self.num_worlds}")
        if self.decimation <= 0:
            raise ValueError(f"decimation must be positive, got {self.decimation}")
        if self.physics_dt_s <= 0.0:
            raise ValueError(f"physics_dt_s must be positive, got {self.physics_dt_s}")

    @property
    def policy_dt_s(self) -> float:
        return self.physics_dt_s * self.decimation
