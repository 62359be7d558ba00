"""APT-Warp: the APT-RL locomotion pipeline on NVIDIA Warp and Newton."""

__version__ = "0.1.0"
