"""Scores of a reconstruction against the truth, in metres and in % of the volume-equivalent radius.

Definitions (tau = ``evaluation.tolerance`` x R):

* accuracy — distances reconstruction -> truth (exact point-to-triangle): mean, median, 95th percentile,
  and the signed mean (bias; positive outside);
* completeness — share of truth samples within tau of the reconstruction, over the observed part (lit and
  seen in at least one frame) and over the whole surface;
* precision — share of reconstruction samples within tau of the truth; F-score = 2PR / (P + R) with
  R = observed completeness (Knapitsch et al. 2017, Tanks and Temples; Schöps et al. 2017, ETH3D), and
  ``fscore_all`` with R = completeness over the whole surface (what a fly-by that sees half the body
  can reach at most);
* chamfer — (mean accuracy + mean truth_observed -> reconstruction distance) / 2;
* Hausdorff — the larger of the two one-sided maxima (over the observed truth).
"""

from __future__ import annotations

import numpy as np


def volume_radius(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Volume-equivalent radius [m] of a closed mesh (divergence theorem)."""
    tri = vertices[faces]
    volume = abs(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum()) / 6.0
    return float((3.0 * volume / (4.0 * np.pi)) ** (1.0 / 3.0))


def sample_surface(vertices: np.ndarray, faces: np.ndarray, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Area-uniform samples on a mesh: points (count, 3) and the unit normal of each sample's face."""
    rng = np.random.default_rng(seed)
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(cross, axis=1)
    face = rng.choice(len(faces), size=count, p=area / area.sum())
    r1, r2 = rng.random(count), rng.random(count)
    s = np.sqrt(r1)
    pts = tri[face, 0] * (1 - s)[:, None] + tri[face, 1] * (s * (1 - r2))[:, None] + tri[face, 2] * (s * r2)[:, None]
    normals = cross[face] / np.maximum(area[face], 1e-300)[:, None]
    return pts, normals


def nearest_point_distance(queries: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance from each query to the nearest of ``points`` (a reconstruction without a mesh)."""
    from scipy.spatial import cKDTree

    return cKDTree(points).query(queries, k=1)[0]


def scores(acc: np.ndarray, acc_signed: np.ndarray, comp: np.ndarray, observed: np.ndarray, radius: float,
           tau: float) -> dict:
    """All metrics from the two distance sets; ``comp`` over all truth samples, ``observed`` their mask."""
    comp_obs = comp[observed] if observed.any() else comp
    precision = float(np.mean(acc <= tau)) if len(acc) else 0.0
    recall = float(np.mean(comp_obs <= tau)) if len(comp_obs) else 0.0
    recall_all = float(np.mean(comp <= tau)) if len(comp) else 0.0
    f = lambda p, r: 2 * p * r / (p + r) if p + r > 0 else 0.0  # noqa: E731
    out = {
        "accuracy_mean_m": float(np.mean(acc)), "accuracy_median_m": float(np.median(acc)),
        "accuracy_p95_m": float(np.percentile(acc, 95)), "bias_m": float(np.mean(acc_signed)),
        "chamfer_m": float((np.mean(acc) + np.mean(comp_obs)) / 2.0),
        "hausdorff_m": float(max(np.max(acc), np.max(comp_obs))),
    }
    out.update({k[:-2] + "_pct_R": 100.0 * v / radius for k, v in list(out.items())})
    out.update({
        "completeness_observed": recall, "completeness_all": recall_all,
        "observed_fraction": float(np.mean(observed)), "precision": precision,
        "fscore": f(precision, recall), "fscore_all": f(precision, recall_all),
        "samples_reconstruction": int(len(acc)), "samples_truth": int(len(comp)),
    })
    return out
