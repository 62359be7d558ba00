"""The APT locomotion environment (rsl-rl VecEnv over Newton worlds)."""

from apt_warp.env.config import (
    CommandConfig,
    EnvConfig,
    RandomizationConfig,
    RewardConfig,
    TerminationConfig,
)
from apt_warp.env.env import AptEnv

__all__ = ["AptEnv", "CommandConfig", "EnvConfig", "RandomizationConfig", "RewardConfig", "TerminationConfig"]
