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


def _pca2(x: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """First two principal-component scores of x [n, d] and the explained variance ratios."""
    centred = x.double() - x.double().mean(0)
    _, s, vh = torch.linalg.svd(centred, full_matrices=False)
    var = s.square()
    return (centred @ vh[:2].T).numpy(), (var / var.sum()).numpy()


@torch.no_grad()
def latent_pca(model: TVAE, data: MotionTensors, windows: Windows, cycles: Windows | None = None) -> dict:
    """PCA of the encoder means of ``windows``; with ``cycles`` (every window of some trajectories)
    also the PCA of the per-trajectory cycle average of mu, which removes the gait phase."""
    mu, _ = encode(model, data, windows)
    pcs, explained = _pca2(mu.cpu())
    traj = windows.traj.cpu()
    out = {"pcs": pcs, "explained": explained, "gait": data.gait.cpu()[traj].numpy(),
           "speed": data.speed.cpu()[traj].numpy()}
    if cycles is not None and len(cycles):
        mu_c, _ = encode(model, data, cycles)
        ids, inv = torch.unique(cycles.traj.cpu(), return_inverse=True)
        mean = torch.zeros(len(ids), mu_c.shape[1], dtype=torch.float64).index_add_(0, inv, mu_c.cpu().double())
        mean /= torch.bincount(inv, minlength=len(ids)).double()[:, None]
        cpcs, cexp = _pca2(mean)
        out["cycle"] = {"pcs": cpcs, "explained": cexp, "gait": data.gait.cpu()[ids].numpy(),
                        "speed": data.speed.cpu()[ids].numpy()}
    return out


def plot_latent_pca(pca: dict, path: str | Path, title: str = "") -> Path:
    """PC1/PC2 of the encoder means by gait and by commanded speed, and (when computed) of the
    cycle-averaged means per trajectory by speed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = 3 if "cycle" in pca else 2
    fig, axes = plt.subplots(1, panels, figsize=(5.4 * panels + 0.6, 4.6), constrained_layout=True)
    colours = {"trot": "tab:blue", "bound": "tab:orange"}
    markers = {"trot": "o", "bound": "^"}
    pcs, gait, ev = pca["pcs"], pca["gait"], pca["explained"]
    for name in colours:
        sel = gait == GAIT_ID[name]
        axes[0].scatter(pcs[sel, 0], pcs[sel, 1], s=4, alpha=0.5, c=colours[name], label=f"{name} ({sel.sum()})")
    axes[0].legend(markerscale=3)
    axes[0].set_title("encoder mean per window, by gait")
    _speed_panel(fig, axes[1], pca, "encoder mean per window, by speed", markers, s=4)
    if panels == 3:
        _speed_panel(fig, axes[2], pca["cycle"], "cycle-averaged mean per trajectory", markers, s=12)
    for ax, e in zip(axes, (ev, ev, pca.get("cycle", {}).get("explained"))):
        ax.set_xlabel(f"PC1 ({100 * e[0]:.1f}% var)")
        ax.set_ylabel(f"PC2 ({100 * e[1]:.1f}% var)" if len(e) > 1 else "PC2")
    if title:
        fig.suptitle(title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _speed_panel(fig, ax, pca: dict, title: str, markers: dict, s: float) -> None:
    pcs, gait, speed = pca["pcs"], pca["gait"], pca["speed"]
    sc = None
    for name, marker in markers.items():
        sel = gait == GAIT_ID[name]
        sc = ax.scatter(pcs[sel, 0], pcs[sel, 1], s=s, alpha=0.7, c=speed[sel], cmap="viridis", marker=marker,
                        vmin=float(speed.min()), vmax=float(speed.max()), label=name)
    if sc is not None:
        fig.colorbar(sc, ax=ax, label="commanded speed [m/s]")
    ax.legend(markerscale=2)
    ax.set_title(f"{title} (o trot, ^ bound)", fontsize=10)
