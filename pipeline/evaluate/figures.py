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
    # a 2x2 footprint per sample, so that area-uniform samples leave no pinholes through which the far
    # side shows (1 px wider limb); one depth sort over all footprints makes the nearest write last
    iu0, iv0 = np.floor(u).astype(int), np.floor(v).astype(int)
    iu = np.concatenate([iu0, iu0 + 1, iu0, iu0 + 1])
    iv = np.concatenate([iv0, iv0, iv0 + 1, iv0 + 1])
    ok = (iu >= 0) & (iu < size) & (iv >= 0) & (iv < size)
    key, d, vals = (iv * size + iu)[ok], np.tile(depth, 4)[ok], np.tile(np.asarray(values, float), 4)[ok]
    order = np.argsort(-d, kind="stable")  # nearest first; keep each pixel's first (NumPy does not
    pixel, first = np.unique(key[order], return_index=True)  # promise which duplicate assignment wins)
    img = np.full(size * size, np.nan)
    img[pixel] = vals[order][first]
    return img.reshape(size, size)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit area-weighted vertex normals (n, 3)."""
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 x area
    vn = np.zeros_like(vertices, dtype=np.float64)
    for k in range(3):
        np.add.at(vn, faces[:, k], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)


def overlay_figure(truth_v, truth_f, recon_v, recon_f, recon_err, truth_dist, truth_observed_v, tau: float,
                   view: np.ndarray, size: int = 280, seed: int = 0) -> bytes:
    """Three panels: truth shaded; reconstruction by signed error [m]; truth by completeness."""
    fig = rep.new_figure(11.0, 3.9)
    up = np.array([0.0, 0.0, 1.0]) if abs(view[2]) < 0.9 * np.linalg.norm(view) else np.array([1.0, 0.0, 0.0])
    extent = 1.1 * float(np.abs(truth_v).max())
    n = 12 * size * size  # ~20 near-side samples per 2x2 footprint: holes are e^-20 unlikely
    tp, _ = sample_surface(truth_v, truth_f, n, seed)
    # per-sample truth values from the nearest truth vertex (vertex values carry the exact distances)
    from scipy.spatial import cKDTree

    nearest = cKDTree(truth_v).query(tp, k=1)[1]
    light = view / np.linalg.norm(view)
    # shaded with area-weighted vertex normals: the facets' own normals speckle a rough truth mesh
    shade = splat(tp, np.clip(vertex_normals(truth_v, truth_f)[nearest] @ light, 0, 1), view, up, size, extent)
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
    ax.imshow(np.where(np.isnan(shade), np.nan, 0.85), cmap="gray", vmin=0, vmax=1)  # truth outline: not covered
    im = ax.imshow(err_img, cmap="RdBu_r", vmin=-lim, vmax=lim)
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02).set_label("signed error [m] (+ outside)", fontsize=8)
    ax.set_title("reconstruction by error (grey: none)", fontsize=9)
    ax = panels[2]
    from matplotlib.colors import ListedColormap

    ax.imshow(comp, cmap=ListedColormap(["#d62728", "#bbbbbb", "#2ca02c"]), vmin=0, vmax=1)
    ax.set_title(f"truth: green within tau={tau:.2f} m, red missed, grey unobserved", fontsize=8)
    for ax in panels:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.subplots_adjust(left=0.02, right=0.98, wspace=0.45)  # room for the colour bar's label
    return rep.figure_png(fig)


def error_histogram(series: list[tuple[str, np.ndarray, bool]], radius: float, tau: float) -> bytes:
    """Reconstruction -> truth distance histograms in % R, each series on its own axes.

    ``series``: (label, distances [m], rejected). Each panel's axis ends at that series' 99th percentile
    (the share beyond it is stated in the title), so one grossly wrong model (a mirror image at 600 % R)
    no longer squashes the others into one spike; rejected candidates come last, grey, marked as such.
    """
    series = [s for s in series if len(s[1])]
    series = [s for s in series if not s[2]] + [s for s in series if s[2]]
    n = max(len(series), 1)
    cols = min(n, 3)
    rows = (n + cols - 1) // cols
    fig = rep.new_figure(3.4 * cols, 2.4 * rows)
    tau_pct = 100.0 * tau / radius
    for k, (label, d, rejected) in enumerate(series):
        ax = fig.add_subplot(rows, cols, k + 1)
        pct = 100.0 * np.asarray(d, float) / radius
        clip = float(np.percentile(pct, 99))
        hi = max(clip, 1.2 * tau_pct)
        low = float(np.percentile(pct, 1))
        lo = 0.0 if low < 0.5 * hi else low  # a model far off the surface: no empty axis from 0
        ax.hist(pct[(pct >= lo) & (pct <= hi)], bins=50, range=(lo, hi), histtype="stepfilled",
                color="#9e9e9e" if rejected else "#1f77b4", alpha=0.8)
        ax.axvline(tau_pct, color="k", ls="--", lw=0.8)
        beyond = float(np.mean((pct > hi) | (pct < lo))) * 100.0
        title = f"{'REJECTED: ' if rejected else ''}{label}\nmedian {np.median(pct):.2f} % R; clipped at p99 " \
                f"{clip:.2f} % R ({beyond:.1f} % outside)"
        ax.set_title(title, fontsize=7, color="#777777" if rejected else "black")
        ax.set_xlabel("distance to truth [% of R] (dashed: tau)", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.set_yticks([])
    fig.tight_layout()
    return rep.figure_png(fig)
