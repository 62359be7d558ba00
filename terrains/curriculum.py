"""Terrain curriculum on lanes: each env holds a (type, level) and moves one level per reset.

Rule (legged_gym's, the paper's reference, adapted to lanes that are longer than one episode's run):
at an env's reset, with ``p`` its progress along the lane (+x) and ``d`` the planar distance from its
spawn point, and ``c`` the commanded distance of the episode (``sum |v_cmd_xy| dt``, capped at the
lane length):

* promote (level + 1) if ``p >= promote_distance_m``: it crossed its lane's first obstacle
  (legged_gym: walked out of its 8 m tile, i.e. 4 m from the centre). Distance in any other
  direction crosses nothing on a lane, hence ``p``, not ``d``;
* demote (level - 1, not below 0) if ``d < demote_ratio * c`` and not promoted (it did not follow its
  commands; legged_gym's 0.5); with ``demote_over_full_episode`` the env passes as ``c`` the command over
  the whole episode length, as legged_gym does;
* an env promoted beyond the top level wraps to a uniformly random level (legged_gym), so the
  hardest lanes do not fill up with envs that have mastered them.

The type (column) never changes. Torch tensors on the env device; the random source for the wrap
is a ``torch.Generator`` on that device whose state is part of :meth:`state_dict`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from terrains.config import TYPE_ID
from terrains.terrain import Terrain


# the CurriculumConfig fields that place envs on levels at the start (the rest is the rule and the types)
PLACEMENT_FIELDS = ("init_max_level", "init_level_shares", "fixed_level", "fixed_levels")
# the promote / demote rule's own fields: a warm start goes on under its run's rule unless the command sets them
RULE_FIELDS = ("promote_distance_m", "demote_ratio", "demote_over_full_episode")


@dataclass(frozen=True)
class CurriculumConfig:
    promote_distance_m: float | None = None
    """Progress along the lane (+x) from the spawn point that earns a promotion [m]; ``None``: past the
    far end of the first section's longest obstacle (``TerrainConfig.first_obstacle_end_m``)."""
    demote_ratio: float = 0.5
    demote_over_full_episode: bool = False
    """Demote against the command over the full episode length (legged_gym's: the distance so far plus the
    current command's speed times the time left), so that a robot that falls early falls short; off: the
    command over the episode so far, which a robot that tracks until it falls has covered."""
    init_max_level: int = 1
    """New envs start uniformly in levels 0..init_max_level (default: the two flat levels; legged_gym's
    ``max_init_terrain_level`` is 5 of 10)."""
    type_weights: tuple[float, ...] | None = None
    """Share of envs per terrain type (``None``: equal); envs are dealt out in this proportion."""
    fixed_level: int | None = None
    """Evaluation: every env stays on this level index and the rule never moves it; the terrain may
    then be built with only this level (``TerrainConfig.levels``)."""
    fixed_levels: tuple[int, ...] | None = None
    """Evaluation of several levels in one env (the scorecard's lanes): env ``i`` holds type ``i % T``
    and level ``fixed_levels[(i // T) % L]`` (T types, L levels), replica ``(i // (T L)) % replicas``,
    and the rule never moves it; the terrain may be built with only these levels."""
    init_level_shares: tuple[tuple[float, ...], ...] | None = None
    """Per terrain type (the course's type order) the share of its envs that start on each level, in
    place of ``init_max_level``: a warm start continues the levels its run reached (``--warm-start``
    reads them from the policy file). Each type's envs get the levels in these proportions (largest
    remainders), shuffled by the curriculum's generator."""

    def promote_distance_for(self, tc) -> float:
        """The promotion distance [m] on the course ``tc`` (a ``TerrainConfig``)."""
        return float(tc.first_obstacle_end_m if self.promote_distance_m is None else self.promote_distance_m)

    @property
    def held_levels(self) -> tuple[int, ...] | None:
        """The level indices the envs are held on (``fixed_levels``, or ``fixed_level`` alone); None: the rule
        moves them."""
        if self.fixed_levels is not None:
            return tuple(self.fixed_levels)
        return None if self.fixed_level is None else (self.fixed_level,)

    def check(self, tc) -> None:
        """Raise ``ValueError`` where this config does not fit the course ``tc`` (a ``TerrainConfig``)."""
        fixed = self.held_levels
        if self.fixed_level is not None and self.fixed_levels is not None:
            raise ValueError("fixed_level and fixed_levels exclude each other")
        if self.fixed_levels is not None:
            if not self.fixed_levels or len(set(self.fixed_levels)) != len(self.fixed_levels):
                raise ValueError(f"fixed_levels must be distinct level indices, got {self.fixed_levels}")
            if self.init_level_shares is not None or self.type_weights is not None:
                raise ValueError("fixed_levels deals the envs itself: no init_level_shares or type_weights")
        if fixed is not None:
            missing = sorted(set(fixed) - set(tc.level_indices))
            if missing:
                name = "fixed_level" if self.fixed_levels is None else "fixed_levels"
                raise ValueError(f"{name} {', '.join(map(str, missing))} is not among the terrain's levels "
                                 f"{tc.level_indices}")
        elif tc.levels is not None and tuple(tc.levels) != tuple(range(tc.num_levels)):
            raise ValueError("the curriculum needs every level; build the terrain with levels=None")
        if self.promote_distance_m is not None and not self.promote_distance_m > 0:
            raise ValueError(f"promote_distance_m must be > 0, got {self.promote_distance_m}")
        if not 0 <= self.init_max_level < tc.num_levels:
            raise ValueError(f"init_max_level {self.init_max_level} outside the course's levels "
                             f"0..{tc.num_levels - 1}")
        if self.init_level_shares is not None:
            w = np.asarray(self.init_level_shares, dtype=np.float64)
            if w.shape != (len(tc.types), tc.num_levels):
                raise ValueError(f"init_level_shares needs {len(tc.types)} types x {tc.num_levels} levels, "
                                 f"got shape {w.shape}")
            if np.any(w < 0) or np.any(w.sum(axis=1) <= 0):
                raise ValueError("init_level_shares must be >= 0 with a positive sum for every type")
            if fixed is not None:
                raise ValueError("init_level_shares and fixed_level exclude each other")


def level_moves(displacement_m: torch.Tensor, commanded_distance_m: torch.Tensor, promote_distance_m: float,
                demote_ratio: float, lane_length_m: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The rule's verdict per episode: (promote, demote) bool masks from the planar displacement (n, 2) [m]
    and the commanded distance (n,) [m], which is capped at the lane length (a lane is all there is
    to walk along)."""
    c = torch.clamp(commanded_distance_m, max=lane_length_m)
    up = displacement_m[:, 0] >= promote_distance_m
    down = (displacement_m.norm(dim=1) < demote_ratio * c) & ~up
    return up, down


# log keys of the curriculum's spread (the env logs them every step): the mean level index of each type,
# and the share of envs on each level index
LEVEL_BY_TYPE_PREFIX = "Curriculum/level/"
LEVEL_SHARE_PREFIX = "Curriculum/level_share/"


class LaneCurriculum:
    """Per-env (type, level, replica) -> lane, spawn origins, and the promotion rule."""

    def __init__(self, terrain: Terrain, num_envs: int, device: str | torch.device = "cpu",
                 cfg: CurriculumConfig | None = None, seed: int = 0):
        tc = terrain.config
        self.cfg = cfg or CurriculumConfig()
        self.cfg.check(tc)
        held = self.cfg.held_levels
        self.frozen = held is not None  # the rule never moves an env
        self.device = torch.device(device)
        self.num_envs = int(num_envs)
        self.num_types = len(tc.types)
        self.num_levels = tc.num_levels
        self.replicas = tc.replicas
        self.lane_length_m = float(tc.spawn_to_lane_end_m)
        self.promote_distance_m = self.cfg.promote_distance_for(tc)
        self.lane_of = torch.as_tensor(terrain.lane_of(), dtype=torch.long, device=self.device)
        self.lane_origins = torch.as_tensor(terrain.lane_origins, dtype=torch.float32, device=self.device)
        self.column_type_id = torch.as_tensor([TYPE_ID[t] for t in tc.types], dtype=torch.long, device=self.device)
        self._type_names = tuple(tc.types)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(int(seed))

        # in place by update_masked (CUDA-graphed resets hold these tensors)
        self.promoted_share = torch.zeros((), device=self.device)
        self.demoted_share = torch.zeros((), device=self.device)
        self.env_type = self._deal_types().to(self.device)
        self.env_replica = (torch.arange(self.num_envs, device=self.device) // self.num_types) % self.replicas
        if held is not None:  # one level: env_level = that level, env_replica as above
            levels = torch.as_tensor(held, dtype=torch.long, device=self.device)
            k = torch.arange(self.num_envs, device=self.device) // self.num_types
            self.env_level = levels[k % len(levels)]
            self.env_replica = (k // len(levels)) % self.replicas
        elif self.cfg.init_level_shares is not None:
            self.env_level = self._dealt_levels(np.asarray(self.cfg.init_level_shares, dtype=np.float64))
        else:
            self.env_level = torch.randint(0, self.cfg.init_max_level + 1, (self.num_envs,), device=self.device,
                                           generator=self.generator)

    def _deal_types(self) -> torch.Tensor:
        """Env -> type column, round-robin, or in proportion to ``type_weights``."""
        w = self.cfg.type_weights
        if w is None:
            return torch.arange(self.num_envs) % self.num_types
        w = np.asarray(w, dtype=np.float64)
        if w.shape != (self.num_types,) or np.any(w < 0) or w.sum() <= 0:
            raise ValueError(f"type_weights needs {self.num_types} non-negative weights, got {self.cfg.type_weights}")
        counts = np.floor(w / w.sum() * self.num_envs).astype(int)
        counts[np.argsort(-w)[: self.num_envs - counts.sum()]] += 1
        return torch.as_tensor(np.repeat(np.arange(self.num_types), counts), dtype=torch.long)

    def _dealt_levels(self, shares: np.ndarray) -> torch.Tensor:
        """Env -> level with each type's envs in the proportions of ``shares[type]`` (largest remainders),
        in an order drawn from the generator."""
        env_type = self.env_type.cpu().numpy()
        level = torch.zeros(self.num_envs, dtype=torch.long)
        for t in range(self.num_types):
            envs = np.flatnonzero(env_type == t)
            quota = shares[t] / shares[t].sum() * len(envs)
            counts = np.floor(quota).astype(int)
            counts[np.argsort(-(quota - counts), kind="stable")[: len(envs) - counts.sum()]] += 1
            levels = torch.as_tensor(np.repeat(np.arange(self.num_levels), counts), dtype=torch.long)
            order = torch.randperm(len(envs), generator=self.generator, device=self.device).cpu()
            level[torch.as_tensor(envs)] = levels[order]
        return level.to(self.device)

    # ------------------------------------------------------------------ queries
    @property
    def env_lane(self) -> torch.Tensor:
        """(num_envs,) lane index of every env."""
        return self.lane_of[self.env_type, self.env_level, self.env_replica]

    @property
    def env_type_id(self) -> torch.Tensor:
        """(num_envs,) generator id (``terrains.config.TYPE_ID``) of every env's type.

        ``env_type`` is the column in ``terrain.config.types``; the two agree only when the course
        has all types in the default order.
        """
        return self.column_type_id[self.env_type]

    def origins(self, env_ids: torch.Tensor | None = None) -> torch.Tensor:
        """(n, 3) spawn points on the terrain surface [m] (add the base height yourself)."""
        lanes = self.env_lane if env_ids is None else self.env_lane[env_ids]
        return self.lane_origins[lanes]

    def mean_level(self) -> torch.Tensor:
        return self.env_level.float().mean()

    @property
    def type_names(self) -> tuple[str, ...]:
        """The type of each column of ``env_type`` (``terrain.config.types``)."""
        return self._type_names

    def type_mean_levels(self) -> torch.Tensor:
        """(num_types,) mean level index of the envs of each type (0 for a type with no env); fixed-size
        scatters, no host sync, so a CUDA graph can hold it."""
        level = torch.zeros(self.num_types, device=self.device).scatter_add_(0, self.env_type, self.env_level.float())
        count = torch.zeros(self.num_types, device=self.device).scatter_add_(
            0, self.env_type, torch.ones_like(self.env_level, dtype=torch.float32))
        return level / torch.clamp(count, min=1.0)

    def level_shares(self) -> torch.Tensor:
        """(num_levels,) share of the envs on each level index."""
        ones = torch.ones_like(self.env_level, dtype=torch.float32)
        return torch.zeros(self.num_levels, device=self.device).scatter_add_(0, self.env_level, ones) / self.num_envs

    # ------------------------------------------------------------------ the rule
    def _apply(self, env_ids: torch.Tensor, displacement_m: torch.Tensor, commanded_distance_m: torch.Tensor,
               wrap_u: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """Move ``env_ids``' levels by the rule; returns their (promoted, demoted) bool masks."""
        disp = torch.as_tensor(displacement_m, device=self.device, dtype=torch.float32).reshape(-1, 2)
        c = torch.as_tensor(commanded_distance_m, device=self.device, dtype=torch.float32)
        up, down = level_moves(disp, c, self.promote_distance_m, self.cfg.demote_ratio, self.lane_length_m)
        level = self.env_level[env_ids] + up.long() - down.long()
        if wrap_u is None:
            wrap = torch.randint(0, self.num_levels, level.shape, device=self.device, generator=self.generator)
        else:
            wrap = (wrap_u * self.num_levels).long().clamp(max=self.num_levels - 1)
        level = torch.where(level >= self.num_levels, wrap, torch.clamp(level, min=0))
        self.env_level[env_ids] = level
        return up, down

    def update(self, env_ids: torch.Tensor, displacement_m: torch.Tensor, commanded_distance_m: torch.Tensor,
               wrap_u: torch.Tensor | None = None) -> torch.Tensor:
        """Apply the rule to the envs being reset; returns their new spawn origins (n, 3).

        ``displacement_m`` (n, 2): each env's planar displacement from its spawn point [m];
        ``commanded_distance_m`` (n,) [m]. ``wrap_u``: uniform [0, 1) draws for the wrap's random level,
        per entry (default: from the curriculum's generator).
        """
        env_ids = torch.as_tensor(env_ids, device=self.device, dtype=torch.long)
        if not self.frozen:
            self._apply(env_ids, displacement_m, commanded_distance_m, wrap_u)
        return self.origins(env_ids)

    def update_masked(self, reset: torch.Tensor, displacement_m: torch.Tensor, commanded_distance_m: torch.Tensor,
                      wrap_u: torch.Tensor | None = None) -> None:
        """The same rule for the envs where the bool ``reset[num_envs]`` is set; inputs are per env.
        Also sets :attr:`promoted_share` and :attr:`demoted_share` to the shares of these resets that
        the rule promoted / demoted (kept as they were when no env resets), for logging. A demotion on
        level 0 counts though the level stays: the share says how many episodes fell short of their
        commands, which matters most while every env is on the lowest level.

        No indexing by a variable number of envs: no host synchronisation, CUDA-graph friendly.
        """
        if self.frozen:
            return
        reset = torch.as_tensor(reset, device=self.device, dtype=torch.bool)
        old = self.env_level.clone()
        up, down = self._apply(torch.arange(self.num_envs, device=self.device), displacement_m, commanded_distance_m,
                               wrap_u)
        self.env_level.copy_(torch.where(reset, self.env_level, old))
        n = reset.sum()
        for share, moved in ((self.promoted_share, up), (self.demoted_share, down)):
            share.copy_(torch.where(n > 0, (moved & reset).sum() / n.clamp(min=1), share))

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        return {
            "env_type": self.env_type.clone(),
            "env_level": self.env_level.clone(),
            "env_replica": self.env_replica.clone(),
            "generator": self.generator.get_state(),
            "num_types": self.num_types,
            "num_levels": self.num_levels,
            "replicas": self.replicas,
        }

    def load_state_dict(self, state: dict) -> None:
        for key in ("num_types", "num_levels", "replicas"):
            if int(state[key]) != int(getattr(self, key)):
                raise ValueError(f"curriculum checkpoint has {key}={state[key]}, this terrain has {getattr(self, key)}")
        if state["env_level"].shape[0] != self.num_envs:
            raise ValueError(f"curriculum checkpoint is for {state['env_level'].shape[0]} envs, not {self.num_envs}")
        for key in ("env_type", "env_level", "env_replica"):  # in place: CUDA-graphed resets hold these tensors
            getattr(self, key).copy_(state[key])
        self.generator.set_state(state["generator"].cpu() if hasattr(state["generator"], "cpu") else state["generator"])
