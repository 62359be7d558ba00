"""After training: torque error per gait and the latent PCA plot (paper Fig. 5A)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from apt_warp.layouts import GAIT_ID
from apt_warp.tvae.data import MotionTensors
from apt_warp.tvae.model import TVAE, reparameterize
from apt_warp.tvae.trainer import LatentTargets, Windows, encode


def _torque_limits() -> np.ndarray | None:
    try:
        from robots import load_robot_spec

        return np.asarray(load_robot_spec().torque_limit_Nm, dtype=np.float64)
    except Exception:  # MuJoCo missing or MJCF unreadable: report the data-relative error only
        return None


@torch.no_grad()
def _rmse_per_joint(frozen, gait_id: int, targets: LatentTargets, sample: bool, chunk: int = 16384) -> np.ndarray:
    g = torch.Generator(device=targets.mu.device).manual_seed(12345)
    sq = torch.zeros(targets.torque.shape[1], dtype=torch.float64, device=targets.mu.device)
    for i in range(0, len(targets), chunk):
        mu, lv = targets.mu[i : i + chunk], targets.logvar[i : i + chunk]
        z = reparameterize(mu, lv, g) if sample else mu
        gait = torch.full((z.shape[0],), gait_id, dtype=torch.long, device=z.device)
        sq += (frozen(z, gait) - targets.torque[i : i + chunk]).double().square().sum(0)
    return (sq / max(len(targets), 1)).sqrt().cpu().numpy()


def torque_report(frozen, gait: str, targets: LatentTargets, min_scale_Nm: float = 1e-3) -> dict:
    """RMSE [N m] of the torques RL will get (``FrozenDecoders``, HAA masked) for one gait.

    Measured with z = mu and with z ~ q(z|s) (fixed noise), absolute and relative to the per-joint
    standard deviation of that gait's torques in ``targets``; joints with (near) constant torque (the
    HAA joints of the 2D data) have no scale and report ``None``.
    """
    scale = targets.torque.double().std(0, unbiased=False).cpu().numpy()
    active = scale > min_scale_Nm
    out = {"windows": len(targets), "torque_std_per_joint_Nm": scale.tolist()}
    limits = _torque_limits()
    for name, sample in (("sampled_z", True), ("mean_z", False)):
        per = _rmse_per_joint(frozen, GAIT_ID[gait], targets, sample)
        rel = np.where(active, per / np.where(active, scale, 1.0), np.nan)
        out[name] = {
            "rmse_Nm": float(np.sqrt(np.mean(per**2))),
            "rmse_active_joints_Nm": float(np.sqrt(np.mean(per[active] ** 2))) if active.any() else None,
            "rmse_per_joint_Nm": per.tolist(),
            "rmse_over_std_per_joint": [None if np.isnan(r) else float(r) for r in rel],
            "rmse_over_std": float(np.sqrt(np.mean(per[active] ** 2) / np.mean(scale[active] ** 2)))
            if active.any()
            else None,
        }
        if limits is not None:
            out[name]["rmse_over_limit_per_joint"] = (per / limits).tolist()
    return out


@torch.no_grad()
def latent_pca(model: TVAE, data: MotionTensors, windows: Windows) -> dict:
    """Project the encoder means of ``windows`` on their first two principal components."""
    mu, _ = encode(model, data, windows)
    mu = mu.double().cpu()
    centred = mu - mu.mean(0)
    _, s, vh = torch.linalg.svd(centred, full_matrices=False)
    var = s.square()
    pcs = centred @ vh[:2].T
    traj = windows.traj.cpu()
    return {
        "pcs": pcs.numpy(),
        "explained": (var / var.sum()).numpy(),
        "gait": data.gait.cpu()[traj].numpy(),
        "speed": data.speed.cpu()[traj].numpy(),
    }


def plot_latent_pca(pca: dict, path: str | Path, title: str = "") -> Path:
    """Two panels: PC1/PC2 of the encoder means coloured by gait, and by commanded speed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pcs, gait, speed, ev = pca["pcs"], pca["gait"], pca["speed"], pca["explained"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), constrained_layout=True)
    colours = {"trot": "tab:blue", "bound": "tab:orange"}
    markers = {"trot": "o", "bound": "^"}
    for name in colours:
        sel = gait == GAIT_ID[name]
        axes[0].scatter(pcs[sel, 0], pcs[sel, 1], s=4, alpha=0.5, c=colours[name], label=f"{name} ({sel.sum()})")
    axes[0].legend(markerscale=3)
    axes[0].set_title("encoder mean, by gait")
    sc = None
    for name in markers:
        sel = gait == GAIT_ID[name]
        sc = axes[1].scatter(
            pcs[sel, 0], pcs[sel, 1], s=4, alpha=0.6, c=speed[sel], cmap="viridis", marker=markers[name],
            vmin=float(speed.min()), vmax=float(speed.max()), label=name,
        )
    if sc is not None:
        fig.colorbar(sc, ax=axes[1], label="commanded speed [m/s]")
    axes[1].legend(markerscale=3)
    axes[1].set_title("encoder mean, by speed (o trot, ^ bound)")
    for ax in axes:
        ax.set_xlabel(f"PC1 ({100 * ev[0]:.1f}% var)")
        ax.set_ylabel(f"PC2 ({100 * ev[1]:.1f}% var)" if len(ev) > 1 else "PC2")
    if title:
        fig.suptitle(title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

