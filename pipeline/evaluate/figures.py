"""Overlay pictures for the report and GUI: the truth shaded, the reconstruction coloured by signed
error, and the truth coloured by completeness, side by side from the closest-approach camera.

Rendering is a NumPy z-buffer of dense area-uniform surface samples (orthographic from the camera's
direction), so it needs no OpenGL and works in batch mode on any machine.
"""

from __future__ import annotations

import numpy as np

from .. import report as rep
from .metrics import sample_surface


def splat(points: np.ndarray, values: np.ndarray, view: np.ndarray, up: np.ndarray, size: int,
          extent: float) -> np.ndarray:
    """Nearest-sample image (size, size) of ``values`` seen along ``view`` (NaN where empty)."""
    w = view / np.linalg.norm(view)
    x = np.cross(up, w)
    x /= np.linalg.norm(x)
    y = np.cross(w, x)
    u = ((points @ x) / extent * 0.5 + 0.5) * (size - 1)
    v = ((-(points @ y)) / extent * 0.5 + 0.5) * (size - 1)
    depth = points @ w  # larger = nearer to a camera at +w
    iu, iv = np.round(u).astype(int), np.round(v).astype(int)
    ok = (iu >= 0) & (iu < size) & (iv >= 0) & (iv < size)
    key = iv[ok] * size + iu[ok]
    order = np.argsort(depth[ok])  # later (nearer) writes win
    img = np.full(size * size, np.nan)
    img[key[order]] = values[ok][order]
    return img.reshape(size, size)


def overlay_figure(truth_v, truth_f, recon_v, recon_f, recon_err, truth_dist, truth_observed_v, tau: float,
                   view: np.ndarray, size: int = 280, seed: int = 0) -> bytes:
    """Three panels: truth shaded; reconstruction by signed error [m]; truth by completeness."""
    fig = rep.new_figure(11.0, 3.9)
    up = np.array([0.0, 0.0, 1.0]) if abs(view[2]) < 0.9 * np.linalg.norm(view) else np.array([1.0, 0.0, 0.0])
    extent = 1.1 * float(np.abs(truth_v).max())
    n = 4 * size * size
    tp, tn = sample_surface(truth_v, truth_f, n, seed)
    # per-sample truth values from the nearest truth vertex (vertex values carry the exact distances)
    from scipy.spatial import cKDTree

    nearest = cKDTree(truth_v).query(tp, k=1)[1]
    light = view / np.linalg.norm(view)
    shade = splat(tp, np.clip(tn @ light, 0, 1), view, up, size, extent)
    status = np.where(~truth_observed_v[nearest], 0.5, np.where(truth_dist[nearest] <= tau, 1.0, 0.0))
    comp = splat(tp, status, view, up, size, extent)
    panels = [fig.add_subplot(131), fig.add_subplot(132), fig.add_subplot(133)]
    ax = panels[0]
    ax.imshow(shade, cmap="gray", vmin=0, vmax=1)
    ax.set_title("truth (shaded)", fontsize=9)
    ax = panels[1]
    if recon_f is not None and len(recon_f):
        rp, _ = sample_surface(recon_v, recon_f, n, seed)
        rnear = cKDTree(recon_v).query(rp, k=1)[1]
        err_img = splat(rp, recon_err[rnear], view, up, size, extent)
    else:
        err_img = splat(recon_v, recon_err, view, up, size, extent)
    lim = max(float(np.nanpercentile(np.abs(recon_err), 95)) if len(recon_err) else tau, 1e-9)
    im = ax.imshow(err_img, cmap="RdBu_r", vmin=-lim, vmax=lim)
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02).set_label("signed error [m] (+ outside)", fontsize=8)
    ax.set_title("reconstruction, error against truth", fontsize=9)
    ax = panels[2]
    from matplotlib.colors import ListedColormap

    ax.imshow(comp, cmap=ListedColormap(["#d62728", "#bbbbbb", "#2ca02c"]), vmin=0, vmax=1)
    ax.set_title(f"truth: green within tau={tau:.2f} m, red missed, grey unobserved", fontsize=8)
    for ax in panels:
        ax.set_xticks([])
        ax.set_yticks([])
    return rep.figure_png(fig)


def error_histogram(values: dict[str, np.ndarray], radius: float, tau: float) -> bytes:
    """Histograms of reconstruction -> truth distances in % R, one curve per candidate."""
    fig = rep.new_figure(6.5, 3.0)
    ax = fig.add_subplot(111)
    for label, d in values.items():
        if len(d):
            ax.hist(100.0 * d / radius, bins=60, histtype="step", label=label, density=True)
    ax.axvline(100.0 * tau / radius, color="k", ls="--", lw=0.8, label="tau")
    ax.set_xlabel("distance to truth [% of R]")
    ax.set_ylabel("density")
    ax.legend(fontsize=7)
    return rep.figure_png(fig)
