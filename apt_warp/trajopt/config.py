"""Typed configuration of the trajectory-optimisation dataset (SPEC section 4, paper "Impulse
scale-based trajectory optimization").

Three dataclasses: :class:`GridConfig` (which trajectories), :class:`ModelConfig` (force shape,
foot paths, limits) and :class:`SolverConfig` (Newton). :func:`dataset_preset` returns the
``default`` (CPU / CI, a few hundred trajectories) or ``paper`` (180,000 trajectories) set.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from apt_warp.physics import GRAVITY_M_S2


@dataclass(frozen=True)
class GridConfig:
    """Sampling grid: speed bins x gaits, uniform samples of height, stance and swing inside."""

    gaits: tuple[str, ...] = ("trot", "bound")
    speed_min_mps: float = -2.0  # paper: -2..7 m/s
    speed_max_mps: float = 7.0
    speed_bin_mps: float = 1.0  # paper: 1 m/s bins (nine of them)
    samples_per_bin: int = 10_000  # paper: 10,000 per bin per gait
    height_range_m: tuple[float, float] = (0.45, 0.50)
    stance_range_s: tuple[float, float] = (0.13, 0.20)
    swing_range_s: tuple[float, float] = (0.15, 0.21)
    max_stance_stroke_frac: float = 0.75
    """The stance foot stays on the ground while the hip moves speed * stance; beyond about 3 m/s
    the paper's 0.13-0.2 s stance would need a stroke longer than the leg can reach. The sampled
    stance is then shrunk by one factor per sample so that the stroke is at most this fraction of
    the reachable stroke at the sampled height (the range keeps its shape). See docs/dataset.md."""
    seed: int = 0

    @property
    def num_bins(self) -> int:
        return int(round((self.speed_max_mps - self.speed_min_mps) / self.speed_bin_mps))


@dataclass(frozen=True)
class ModelConfig:
    """Sagittal single-rigid-body model, ground reaction forces and the leg-level conversion."""

    grf_bezier: tuple[float, ...] = (0.0, 0.8, 1.0, 0.8, 0.0)
    """Control points of the vertical GRF of one stance in normalised stance time (shape only: the
    scale comes from the vertical-impulse balance). Zero ends keep forces continuous at contact."""
    gravity_mps2: float = GRAVITY_M_S2
    dt_s: float = 0.01  # 100 Hz output (SPEC 4)
    hist_steps: int = 2  # joint history "t-2" (MOTION_STATE)
    swing_height_m: float = 0.09
    """Peak foot-sphere lift of the swing clearance curve above the ground [m]. Lower fails more
    bounds on reach (the pitching body lifts the hip away from a low swing foot), higher fails more
    fast trots on joint speed; docs/dataset.md has the sweep."""
    swing_profile_c: float = 30.0
    """Shape of the forward swing (see :func:`apt_warp.trajopt.legs.swing_profile`): 0 is minimum
    jerk; 30 lets the foot lag the hip less after lift-off (3.0 vs 5.6 % of a stride)."""
    swing_lift_power: int = 3
    """Clearance bump (4 s (1-s))^p in z; 3 keeps the foot acceleration continuous at contact changes."""
    min_stance_s: float = 0.015
    """Grid points whose stance had to shrink below this (fast and tall: the swing overshoot alone
    uses the reach) are rejected as ``stance_too_short`` [s]."""
    friction_coef: float = 0.8
    """Friction-cone check |Fx| <= mu Fz; below the MJCF's 1.0 to leave the policy a margin."""
    knee_margin_rad: float = 0.0
    """Extra margin inside the MJCF joint ranges for the reach / joint-limit check [rad]."""


@dataclass(frozen=True)
class SolverConfig:
    """Newton's method on f = e_z^2 + e_th^2 + l1 e_thd^2 + l2 th_max^2 (paper eq. 2)."""

    lambda1: float = 0.5  # paper: 0.5 for both gaits
    lambda2: dict = field(default_factory=lambda: {"trot": 0.0, "bound": 1.0, "pace": 0.0, "gallop": 1.0, "pronk": 0.0})
    alpha: float = 1.0  # paper: full Newton steps
    max_iterations: int = 20
    step_tol: float = 1e-12
    """Stop when the largest Newton step component is below this [m/s, rad, rad/s]."""
    grad_tol: float = 1e-9
    """Converged when the cost gradient norm is below this at the last iterate."""
    residual_tol: float = 1e-10
    """Accepted when (z_T-z_0)^2 + (th_T-th_0)^2 + l1 (thd_T-thd_0)^2 is below this [m^2, rad^2]."""
    smooth_max_power: int = 4
    """th_max is the L_p norm of the pitch over the cycle, (1/T int th^p dt)^(1/p); an even p gives
    a smooth max |th| (0.78 max for a sinusoid at p = 4). Larger p is closer to the max but pure Newton
    (alpha = 1) then oscillates across the kink: 16 % of bounds fail at p = 6, 35 % at p = 8."""
    max_on_periodic_orbit: bool = True
    """Evaluate th_max on the periodic orbit through th_0 (so the regulariser picks th_0 among
    periodic orbits). False is the literal penalty, which trades pitch periodicity for a smaller
    th_max on bounds; docs/dataset.md gives the measured effect."""

    def lambda2_for(self, gait: str) -> float:
        return float(self.lambda2[gait])


@dataclass(frozen=True)
class DatasetConfig:
    grid: GridConfig = field(default_factory=GridConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    solver: SolverConfig = field(default_factory=SolverConfig)
    chunk_size: int = 512
    """Trajectories solved together as one batch of numpy arrays. Small batches keep the working
    arrays in cache: CPU time per trajectory measured 363 us at 8192, 275 at 2048, 238 at 1024,
    226 at 512 (36,000 trajectories, one thread)."""

    def to_dict(self) -> dict:
        return asdict(self)


PRESETS = ("default", "paper")


def dataset_preset(name: str = "default", **grid_overrides) -> DatasetConfig:
    """The named configuration; ``paper`` is the paper's grid, ``default`` a CPU-sized one."""
    if name == "paper":
        grid = GridConfig()
    elif name == "default":
        grid = GridConfig(samples_per_bin=24)  # 9 bins x 24 x 2 gaits = 432 trajectories
    else:
        raise ValueError(f"unknown dataset preset {name!r}; choose from {PRESETS}")
    if grid_overrides:
        grid = GridConfig(**{**asdict(grid), **grid_overrides})
    return DatasetConfig(grid=grid)
