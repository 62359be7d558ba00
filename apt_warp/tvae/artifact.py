"""The saved APT module: one ``torch.save`` file with the encoder, both decoders, config, dataset.

Layout (plain dicts and tensors, loadable with ``torch.load(..., weights_only=True)``)::

    format        "apt_warp.tvae/1"
    net_config    asdict(TVAENetConfig)
    train_config  asdict(TVAETrainConfig)
    seed          int
    encoder       StateEncoder.state_dict()      (includes state_norm.mean/std, raw-state input)
    recon_head    LatentSequenceHead.state_dict() (normalised-state output)
    decoders      {"trot": TorqueDecoder.state_dict(), "bound": ...} (include torque_norm; output N m)
    gaits         ["trot", "bound"]  (index = gait id of FrozenDecoders)
    joint_names   the 12 joints in output order
    state_fields  MOTION_STATE field names
    dataset       fingerprint (path, sha256, sizes)
    split         {"train": int32 [n], "val": int32 [n]} trajectory indices (trot/bound table)
    progress      {"encoder": epochs done, "decoders": {gait: epochs done}}
    history       per-epoch losses of every stage
    metrics       final report (also written to summary.json)

A checkpoint is the same dict plus ``optim`` and ``rng`` (see :mod:`apt_warp.tvae.runner`).
"""

from __future__ import annotations

from dataclasses import asdict, fields
from pathlib import Path

import torch

from apt_warp.layouts import DECODER_GAITS, MOTION_STATE
from apt_warp.tvae.config import TVAENetConfig, TVAETrainConfig
from apt_warp.tvae.model import TVAE, StateEncoder, TorqueDecoder

FORMAT = "apt_warp.tvae/1"


def net_config_from_dict(d: dict) -> TVAENetConfig:
    names = {f.name for f in fields(TVAENetConfig)}
    return TVAENetConfig(**{k: v for k, v in d.items() if k in names})


def train_config_from_dict(d: dict) -> TVAETrainConfig:
    names = {f.name for f in fields(TVAETrainConfig)}
    return TVAETrainConfig(**{k: v for k, v in d.items() if k in names})


def build_payload(model: TVAE, decoders: dict[str, TorqueDecoder], train_cfg: TVAETrainConfig, **extra) -> dict:
    from robots import JOINT_NAMES

    return {
        "format": FORMAT,
        "net_config": asdict(model.cfg),
        "train_config": asdict(train_cfg),
        "encoder": {k: v.detach().cpu() for k, v in model.encoder.state_dict().items()},
        "recon_head": {k: v.detach().cpu() for k, v in model.recon.state_dict().items()},
        "decoders": {g: {k: v.detach().cpu() for k, v in d.state_dict().items()} for g, d in decoders.items()},
        "gaits": list(decoders),
        "joint_names": list(JOINT_NAMES),
        "state_fields": MOTION_STATE.names(),
        **extra,
    }


def load_payload(path: str | Path, map_location="cpu") -> dict:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"TVAE artefact not found: {path}. Make it with `python train.py --task tvae`.")
    payload = torch.load(path, map_location=map_location, weights_only=True)
    if payload.get("format") != FORMAT:
        raise ValueError(f"{path}: not a TVAE artefact (format {payload.get('format')!r}, expected {FORMAT!r})")
    return payload


def load_models(path_or_payload, device: str | torch.device = "cpu"):
    """Rebuild (TVAE, {gait: TorqueDecoder}) from an artefact file or payload, in eval mode."""
    payload = path_or_payload if isinstance(path_or_payload, dict) else load_payload(path_or_payload)
    cfg = net_config_from_dict(payload["net_config"])
    model = TVAE(cfg)
    model.encoder.load_state_dict(payload["encoder"])
    model.recon.load_state_dict(payload["recon_head"])
    decoders = {}
    for g in payload.get("gaits", DECODER_GAITS):
        dec = TorqueDecoder(cfg)
        dec.load_state_dict(payload["decoders"][g])
        decoders[g] = dec.to(device).eval()
    return model.to(device).eval(), decoders


def load_encoder(path: str | Path, device: str | torch.device = "cpu") -> StateEncoder:
    """The frozen state encoder alone (raw 3-frame states -> mu, log sigma^2)."""
    model, _ = load_models(path, device)
    return model.encoder.requires_grad_(False)
