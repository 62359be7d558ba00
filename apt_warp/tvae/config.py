"""Configuration of the TVAE stage: one dataclass for the networks, one for training.

Defaults are the paper's numbers (supplementary "Pretrained APT module: encoder / decoder
training"); :func:`train_config` gives the named presets of ``train.py --task tvae``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from apt_warp.layouts import LATENT_DIM, MOTION_STATE, TORQUE_DIM


@dataclass(frozen=True)
class TVAENetConfig:
    """Shape of the state encoder, its reconstruction head and the torque decoders."""

    state_dim: int = MOTION_STATE.dim  # 69-d proprioceptive state (SPEC 4, table S1 without the action)
    torque_dim: int = TORQUE_DIM  # 12 joint torques [N m]
    latent_dim: int = LATENT_DIM  # z in R^16 (paper, encoder training)
    frames: int = 3  # s_t, s_t+1, s_t+2 (paper, TVAE section)
    d_model: int = 64  # not stated in the paper; 64 = 8 heads x 8 channels (our choice, docs/tvae.md)
    num_heads: int = 8  # paper, encoder training
    num_layers: int = 2  # paper, encoder training
    ff_dim: int = 64  # feed-forward hidden size (paper, encoder training)
    decoder_tokens: int = 3  # torque decoder emits one torque per frame; only the first (tau_t) is used
    # and supervised (paper: "From each decoder's outputs, we use only the first torque vector")

    def __post_init__(self) -> None:
        if self.d_model % self.num_heads:
            raise ValueError(f"d_model {self.d_model} must be divisible by num_heads {self.num_heads}")


@dataclass(frozen=True)
class TVAETrainConfig:
    """Optimisation of the encoder (stage 1) and of each gait's decoder (stage 2)."""

    batch_size: int = 500  # paper, encoder training (decoder: "identical")
    lr: float = 1e-3  # paper, encoder training (Adam)
    encoder_epochs: int = 500  # paper, encoder training
    decoder_epochs: int = 500  # paper, decoder training: "all network parameters are identical"
    kl_weight: float = 0.1  # lambda_KL (paper, TVAE section)
    steps_per_epoch: int | None = None  # None: one full pass over the windows; an int caps it
    window_wrap: bool = True  # windows wrap inside a periodic cycle (docs/tvae.md, "windows")
    data_fraction: float = 1.0  # share of the training trajectories used (dataset-size ablation)
    normalise_on_full_train: bool = True  # normaliser statistics from all training trajectories, whatever
    # data_fraction is, so losses of the ablation are in the same units (docs/tvae.md)
    val_fraction: float = 0.05  # trajectories held out for validation / reported errors
    val_max_windows: int = 20_000  # cap on the validation windows evaluated per epoch
    pca_points: int = 4000  # windows encoded for the latent PCA plot
    grad_clip: float | None = None  # the paper uses none
    time_budget_s: float | None = None  # stop each stage early (at an epoch end) to fit this wall time
    encoder_time_share: float = 0.5  # share of time_budget_s given to the encoder stage
    log_every_steps: int = 50  # tensorboard step-level scalars

    def __post_init__(self) -> None:
        if not 0.0 < self.data_fraction <= 1.0:
            raise ValueError(f"data_fraction must be in (0, 1], got {self.data_fraction}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")


PRESETS = ("default", "paper")


def train_config(preset: str = "default") -> TVAETrainConfig:
    """The named training presets: ``paper`` is the paper's schedule, ``default`` a short CPU run."""
    paper = TVAETrainConfig()
    if preset == "paper":
        return paper
    if preset == "default":
        # A CPU run of well under a minute on the default (small) dataset.
        return replace(paper, encoder_epochs=15, decoder_epochs=30, steps_per_epoch=40, pca_points=2000)
    raise ValueError(f"unknown tvae preset {preset!r}; choose from {PRESETS}")
