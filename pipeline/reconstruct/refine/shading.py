"""Multi-image photoclinometry: refine a mesh so that its shading matches the frames.

The unknowns are one displacement per vertex along the starting mesh's vertex normal (in units of the
mean edge length), one log-albedo per vertex and one log-gain per frame (the exposure and the absolute
radiometric scale: only ratios of brightness are trusted). The forward model of one observation
(vertex i in frame f) is

    I_f(project_f(x_i)) = exp(c_f + b_i) R(mu0, mu, g)

with ``x_i`` the displaced vertex, mu0 / mu the cosines of incidence / emission on the displaced mesh's
area-weighted vertex normal, and R the project's reflectance law up to its albedo (Lambert ``mu0``,
Lommel-Seeliger ``mu0 / (mu0 + mu)``, Oren-Nayar's qualitative model, as rendered by
:mod:`pipeline.render.quicklook` and the Cycles worker). The image is sampled bilinearly at the
projection of the displaced vertex, so the stereo parallax and the shading constrain the same unknowns.

Priors (all dimensionless, like the relative brightness residuals): the umbrella Laplacian of the
displacement (smoothness: the change of slope from one edge to the next), the distance of the anchors
(sparse SfM points, the low frequencies stereo measured) to the displaced surface, a weak pull towards the
starting surface, and a smooth albedo close to the mean (an albedo that varies like the shading would
make any shape fit one image; with the Sun nearly fixed in the body frame through a fly-by, only the
albedo's smoothness separates it from slope).

Observations exclude what the model cannot explain: samples not seen (perspective z-buffer of the
vertices) or in cast shadow (orthographic z-buffer along the Sun), the limb and the terminator (mu or
mu0 below a floor), dark pixels (shadows the starting mesh did not cast, and the area outside a crop
window) and saturated ones. Coarse to fine: at level l the frames are blurred by 2^l px and the
smoothness weighs 4^l times more. The solver is scipy's trust-region least squares with the Jacobian
from finite differences grouped by its sparsity (each residual depends on a vertex's one-ring, its
albedo and its frame's gain), robust (soft L1) against what the masks miss.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

LAWS = ("lambert", "lommel_seeliger", "oren_nayar")


def reflectance(law: str, mu0, mu, cos_g, roughness: float = 0.5):
    """The law's bidirectional reflectance up to its albedo factor (non-negative).

    Parameters
    ----------
    law : str
        One of :data:`LAWS`.
    mu0, mu, cos_g : ndarray
        Cosines of the incidence, emission and phase angles.
    roughness : float
        Oren-Nayar roughness (sigma = roughness * pi / 2, as the renderers use it).
    """
    mu0 = np.maximum(mu0, 0.0)
    mu = np.maximum(mu, 0.0)
    if law == "lambert":
        return mu0
    if law == "lommel_seeliger":
        return mu0 / np.maximum(mu0 + mu, 1e-3)
    if law == "oren_nayar":
        s2 = (roughness * np.pi / 2.0) ** 2
        a = 1.0 - 0.5 * s2 / (s2 + 0.33)
        b = 0.45 * s2 / (s2 + 0.09)
        sin_i = np.sqrt(np.maximum(1.0 - mu0**2, 0.0))
        sin_r = np.sqrt(np.maximum(1.0 - mu**2, 0.0))
        # cos of the azimuth difference from the phase: cos g = mu0 mu + sin_i sin_r cos(dphi)
        with np.errstate(invalid="ignore", divide="ignore"):
            cos_phi = np.where(sin_i * sin_r > 1e-9, (cos_g - mu0 * mu) / np.maximum(sin_i * sin_r, 1e-9), 0.0)
        cos_phi = np.clip(cos_phi, -1.0, 1.0)
        # sin(alpha) tan(beta), alpha = max(theta_i, theta_r), beta = min(...)
        big_i = mu0 < mu
        sin_alpha = np.where(big_i, sin_i, sin_r)
        tan_beta = np.where(big_i, sin_r / np.maximum(mu, 1e-6), sin_i / np.maximum(mu0, 1e-6))
        return mu0 * (a + b * np.maximum(cos_phi, 0.0) * sin_alpha * tan_beta)
    raise ValueError(f"reflectance law '{law}': expected one of {', '.join(LAWS)}")


def vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit area-weighted vertex normals (the sum of the adjacent faces' cross products)."""
    fn = np.cross(verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]])
    n = np.zeros_like(verts)
    for k in range(3):
        for c in range(3):
            n[:, c] += np.bincount(faces[:, k], weights=fn[:, c], minlength=len(verts))
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.maximum(norm, 1e-300)


def adjacency(faces: np.ndarray, n: int) -> sp.csr_matrix:
    """Vertex-vertex adjacency (edges of the faces, symmetric, no diagonal), 0/1 entries."""
    i = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2], faces[:, 1], faces[:, 2], faces[:, 0]])
    j = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0], faces[:, 0], faces[:, 1], faces[:, 2]])
    a = sp.csr_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    a.data[:] = 1.0
    return a


def umbrella(faces: np.ndarray, n: int) -> sp.csr_matrix:
    """Uniform (umbrella) Laplacian: x_i minus the mean of its neighbours."""
    a = adjacency(faces, n)
    deg = np.asarray(a.sum(axis=1)).ravel()
    return (sp.identity(n, format="csr") - sp.diags(1.0 / np.maximum(deg, 1.0)) @ a).tocsr()


def bilinear(stack: np.ndarray, f: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear samples of frames ``stack[f]`` at pixel coordinates (u, v) (pixel centres at +0.5)."""
    (i00, i01, i10, i11), wx, wy = _bilinear_corners(stack, f, u, v)
    return (1 - wy) * ((1 - wx) * i00 + wx * i01) + wy * ((1 - wx) * i10 + wx * i11)


def _bilinear_corners(stack: np.ndarray, f: np.ndarray, u: np.ndarray, v: np.ndarray):
    """The four neighbouring samples (i00, i01, i10, i11) of (u, v) in ``stack[f]`` and the weights (wx, wy)."""
    _, h, w = stack.shape
    x = np.clip(u - 0.5, 0.0, w - 1.000001)
    y = np.clip(v - 0.5, 0.0, h - 1.000001)
    x0 = np.floor(x).astype(np.int64)
    y0 = np.floor(y).astype(np.int64)
    flat = stack.reshape(-1)
    base = f * (h * w) + y0 * w + x0
    return (flat[base], flat[base + 1], flat[base + w], flat[base + w + 1]), x - x0, y - y0


def blur(stack: np.ndarray, sigma_px: float) -> np.ndarray:
    """Each frame blurred by a Gaussian of ``sigma_px`` (the coarse levels of the pyramid)."""
    if sigma_px <= 0:
        return stack
    from scipy.ndimage import gaussian_filter

    return np.stack([gaussian_filter(img, sigma_px, mode="nearest") for img in stack]).astype(stack.dtype)


@dataclass
class Views:
    """The frames and what is known of them (model frame, the mesh's frame).

    ``images`` (n, H, W) linear brightness (any unit: the per-frame gains absorb it); ``R`` (n, 3, 3)
    model -> camera rotations and ``centres`` (n, 3) camera centres (the reconstructed cameras); ``sun``
    (n, 3) unit vectors towards the Sun; pinhole ``f_px``, ``cx``, ``cy``; ``saturation`` the level at and
    above which a pixel is clipped (None: none is).
    """

    images: np.ndarray
    R: np.ndarray
    centres: np.ndarray
    sun: np.ndarray
    f_px: float
    cx: float
    cy: float
    saturation: float | None = None

    def __len__(self) -> int:
        return len(self.images)

    def project(self, f: np.ndarray, x: np.ndarray):
        """Pixel (u, v) and depth of points ``x`` (m, 3) in frames ``f`` (m,)."""
        cam = np.einsum("mij,mj->mi", self.R[f], x - self.centres[f])
        z = cam[:, 2]
        zs = np.where(z > 1e-12, z, 1e-12)
        return self.f_px * cam[:, 0] / zs + self.cx, self.f_px * cam[:, 1] / zs + self.cy, z


@dataclass
class Settings:
    """Weights and limits of :func:`refine` (defaults measured on the tests' height fields).

    ``smoothness`` weighs the umbrella Laplacian of the displacement over the mean edge length (a change
    of slope in radians against a relative brightness error); ``anchor_sigma`` (in edge lengths) is how
    far an anchor may sit from the refined surface for one unit of residual; ``stay_sigma`` (edge
    lengths) the weak pull towards the starting surface; ``albedo_smoothness`` and ``albedo_prior`` the
    weights of the albedo's Laplacian and of its distance to the mean; ``mu_min`` / ``mu0_min`` the limb
    and terminator floors; ``dark`` the fraction of a frame's median lit brightness below which a pixel is
    taken as shadow; ``max_views`` observations per vertex at most (spread over the frames that see and
    light it: bounded memory); ``levels`` the pyramid levels, coarse first; ``max_nfev`` evaluations per
    level; ``loss_scale`` the soft-L1 knee in relative brightness.
    """

    smoothness: float = 0.3
    anchor_sigma: float = 1.0
    stay_sigma: float = 1000.0
    albedo_smoothness: float = 3.0
    albedo_prior: float = 1.0
    mu_min: float = 0.15
    mu0_min: float = 0.1
    dark: float = 0.05
    max_views: int = 8
    levels: tuple = (2, 1, 0)
    max_nfev: int = 25
    loss_scale: float = 0.1
    raster: int = 400


@dataclass
class Result:
    """What :func:`refine` found: displaced vertices, albedo per vertex, gain per frame, and the residuals."""

    vertices: np.ndarray
    displacement_m: np.ndarray
    albedo: np.ndarray
    gains: np.ndarray
    rms: float
    rms_start: float
    observations: int
    levels: list = field(default_factory=list)


class Problem:
    """The least-squares problem of one pyramid level (fixed observation set)."""

    def __init__(self, verts, faces, normals, views: Views, stack, obs_v, obs_f, anchors, settings: Settings,
                 spacing: float, law: str, roughness: float, smooth_scale: float, token=None):
        self.v0, self.faces, self.n0 = verts, faces, normals
        self.views, self.stack = views, stack
        self.obs_v, self.obs_f = obs_v, obs_f
        self.law, self.roughness = law, roughness
        self.s = settings
        self.spacing = spacing
        self.token = token
        n = len(verts)
        self.n = n
        self.lap = umbrella(faces, n)
        self.anchor_idx, self.anchor_d = anchors
        self.w_smooth = settings.smoothness * smooth_scale
        # relative residuals: each frame's brightness over its median lit brightness at the observations
        scale = np.ones(len(stack))
        if len(obs_v):
            u, v, _ = views.project(obs_f, verts[obs_v])
            image = bilinear(stack, obs_f, u, v)
            for f in np.unique(obs_f):
                scale[f] = max(float(np.median(image[obs_f == f])), 1e-12)
        self.frame_scale = scale
        self.inv_scale = 1.0 / self.frame_scale[obs_f]
        self.prior_matrix, self.prior_offset = self._priors()
        self._pairs()

    def split(self, x):
        n = self.n
        return x[:n], x[n:2 * n], x[2 * n:]

    def surface(self, z):
        verts = self.v0 + (z * self.spacing)[:, None] * self.n0
        return verts, vertex_normals(verts, self.faces)

    def predicted(self, x):
        """Model brightness and the sampled image at every observation."""
        z, b, c = self.split(x)
        verts, normals = self.surface(z)
        xv = verts[self.obs_v]
        nv = normals[self.obs_v]
        u, v, _ = self.views.project(self.obs_f, xv)
        image = bilinear(self.stack, self.obs_f, u, v)
        e = self.views.centres[self.obs_f] - xv
        e /= np.linalg.norm(e, axis=1, keepdims=True)
        s = self.views.sun[self.obs_f]
        mu0 = np.einsum("ij,ij->i", nv, s)
        mu = np.einsum("ij,ij->i", nv, e)
        cos_g = np.einsum("ij,ij->i", s, e)
        model = np.exp(c[self.obs_f] + b[self.obs_v]) * reflectance(self.law, mu0, mu, cos_g, self.roughness)
        return model, image

    def residuals(self, x):
        if self.token is not None:
            self.token.check()
        z, b, _ = self.split(x)
        model, image = self.predicted(x)
        photo = (image - model) * self.inv_scale
        return np.concatenate([photo, self.prior_matrix @ x[: 2 * self.n] - self.prior_offset])

    def photometric_rms(self, x) -> float:
        model, image = self.predicted(x)
        return float(np.sqrt(np.mean(((image - model) * self.inv_scale) ** 2))) if len(model) else float("nan")

    def _priors(self):
        """The priors are linear in (z, b): a constant matrix and offset."""
        n, s = self.n, self.s
        na = len(self.anchor_idx)
        zero = sp.csr_matrix((n, n))
        anchor = sp.csr_matrix((np.full(na, 1.0 / s.anchor_sigma), (np.arange(na), self.anchor_idx)), shape=(na, n))
        gauge = sp.csr_matrix(np.full((1, n), np.sqrt(n) / n))
        blocks = [[self.w_smooth * self.lap, zero],
                  [anchor, sp.csr_matrix((na, n))],
                  [sp.identity(n, format="csr") / s.stay_sigma, zero],
                  [zero, s.albedo_smoothness * self.lap],
                  [zero, s.albedo_prior * sp.identity(n, format="csr")],
                  [sp.csr_matrix((1, n)), gauge]]
        matrix = sp.bmat(blocks, format="csr")
        offset = np.concatenate([np.zeros(n), self.anchor_d / s.anchor_sigma, np.zeros(3 * n + 1)])
        return matrix, offset

    def _pairs(self):
        """The (vertex i, vertex j) pairs where vertex i's normal depends on vertex j (i's one-ring), and
        for every observation the entries of its Jacobian row they give."""
        n, faces = self.n, self.faces
        ci, cj = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
        ci, cj = ci.ravel(), cj.ravel()  # 9 (corner of i, corner of j) per face
        pi = faces[:, ci].ravel()  # (F*9,) face-major
        pj = faces[:, cj].ravel()
        keys, inverse = np.unique(pi * n + pj, return_inverse=True)
        self.entry_pair = inverse
        self.entry_corner = np.tile(cj, len(faces))
        self.pair_i, self.pair_j = keys // n, keys % n
        ptr = np.searchsorted(self.pair_i, np.arange(n + 1))
        counts = ptr[self.obs_v + 1] - ptr[self.obs_v]
        starts = np.repeat(ptr[self.obs_v], counts)
        offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        self.row_pair = starts + offsets
        self.row_obs = np.repeat(np.arange(len(self.obs_v)), counts)

    def jacobian(self, x):
        """Analytic Jacobian (sparse) of :meth:`residuals` (the view direction's dependence on the vertex,
        a fraction of an edge over the range, is left out)."""
        n, nf, m = self.n, len(self.views), len(self.obs_v)
        z, b, c = self.split(x)
        verts = self.v0 + (z * self.spacing)[:, None] * self.n0
        faces = self.faces
        xa, xb, xc = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
        # d(face cross product)/d(corner position) = [w]x with w the opposite edge: (c-b, a-c, b-a)
        w = np.stack([xc - xb, xa - xc, xb - xa], axis=1)  # (F, 3 corners, 3)
        q = self.spacing * np.cross(w, self.n0[faces])  # d m_t / d z_corner, (F, 3, 3)
        fn = np.cross(xb - xa, xc - xa)
        mvec = np.zeros_like(verts)
        for k in range(3):
            for d in range(3):
                mvec[:, d] += np.bincount(faces[:, k], weights=fn[:, d], minlength=n)
        # a vertex whose faces collapse has no normal: floor |m| so that its derivatives stay finite
        mnorm = np.maximum(np.linalg.norm(mvec, axis=1), 1e-9 * self.spacing**2)
        normals = mvec / mnorm[:, None]
        qe = q[np.repeat(np.arange(len(faces)), 9), self.entry_corner]  # (F*9, 3)
        pair_vec = np.stack([np.bincount(self.entry_pair, weights=qe[:, d], minlength=len(self.pair_i))
                             for d in range(3)], axis=1)
        iv, f = self.obs_v, self.obs_f
        xv, nv = verts[iv], normals[iv]
        e = self.views.centres[f] - xv
        e /= np.linalg.norm(e, axis=1, keepdims=True)
        sun = self.views.sun[f]
        mu0 = np.einsum("ij,ij->i", nv, sun)
        mu = np.einsum("ij,ij->i", nv, e)
        cos_g = np.einsum("ij,ij->i", sun, e)
        h = 1e-6
        law = lambda a, bb: reflectance(self.law, a, bb, cos_g, self.roughness)  # noqa: E731
        refl = law(mu0, mu)
        d_mu0 = (law(mu0 + h, mu) - law(mu0 - h, mu)) / (2 * h)
        d_mu = (law(mu0, mu + h) - law(mu0, mu - h)) / (2 * h)
        amp = np.exp(c[f] + b[iv])
        model = amp * refl
        # r = (I - model) / scale: dr/dn = -(amp / scale)(R_mu0 s + R_mu e), then through n = m / |m|
        dr_dn = -(amp * self.inv_scale)[:, None] * (d_mu0[:, None] * sun + d_mu[:, None] * e)
        dr_dm = (dr_dn - np.einsum("ij,ij->i", dr_dn, nv)[:, None] * nv) / mnorm[iv][:, None]
        normal_vals = np.einsum("ij,ij->i", dr_dm[self.row_obs], pair_vec[self.row_pair])
        # the image sampled where the displaced vertex projects: dI/du, dI/dv of the bilinear patch
        cam = np.einsum("mij,mj->mi", self.views.R[f], xv - self.views.centres[f])
        zc = np.maximum(cam[:, 2], 1e-12)
        fp = self.views.f_px
        u, v = fp * cam[:, 0] / zc + self.views.cx, fp * cam[:, 1] / zc + self.views.cy
        gu, gv = bilinear_gradient(self.stack, f, u, v)
        du_dcam = np.stack([fp / zc, np.zeros(m), -fp * cam[:, 0] / zc**2], axis=1)
        dv_dcam = np.stack([np.zeros(m), fp / zc, -fp * cam[:, 1] / zc**2], axis=1)
        dI_dcam = gu[:, None] * du_dcam + gv[:, None] * dv_dcam
        dI_dx = np.einsum("mi,mij->mj", dI_dcam, self.views.R[f])
        geo_vals = self.spacing * np.einsum("ij,ij->i", dI_dx, self.n0[iv]) * self.inv_scale
        rows = np.concatenate([self.row_obs, np.arange(m), np.arange(m), np.arange(m)])
        cols = np.concatenate([self.pair_j[self.row_pair], iv, n + iv, 2 * n + f])
        vals = np.concatenate([normal_vals, geo_vals, -model * self.inv_scale, -model * self.inv_scale])
        vals = np.nan_to_num(vals, nan=0.0, posinf=0.0, neginf=0.0)
        photo = sp.csr_matrix((vals, (rows, cols)), shape=(m, 2 * n + nf))
        prior = sp.hstack([self.prior_matrix, sp.csr_matrix((self.prior_matrix.shape[0], nf))])
        return sp.vstack([photo, prior]).tocsr()


def bilinear_gradient(stack: np.ndarray, f: np.ndarray, u: np.ndarray, v: np.ndarray):
    """(dI/du, dI/dv) of the bilinear interpolation of :func:`bilinear` at (u, v)."""
    (i00, i01, i10, i11), wx, wy = _bilinear_corners(stack, f, u, v)
    return (1 - wy) * (i01 - i00) + wy * (i11 - i10), (1 - wx) * (i10 - i00) + wx * (i11 - i01)


def mean_edge(verts: np.ndarray, faces: np.ndarray) -> float:
    """Mean edge length of a triangle mesh."""
    e = np.concatenate([verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 1]],
                        verts[faces[:, 0]] - verts[faces[:, 2]]])
    return float(np.linalg.norm(e, axis=1).mean())


def observations(verts, normals, views: Views, stack, settings: Settings, frames=None):
    """Vertex and frame indices of the usable observations (see the module's masks), at most
    ``settings.max_views`` per vertex, spread over the frames that qualify."""
    from ...evaluate.visibility import effective_raster, lit_mask, seen_mask

    from ..frames import Intrinsics

    n = len(verts)
    centre = verts.mean(axis=0)
    pts = verts - centre
    extent = float(np.ptp(pts, axis=0).max())
    raster = effective_raster(n, settings.raster, per_cell=3.0)
    _, h, w = stack.shape
    intr = Intrinsics(w, h, views.f_px, views.cx, views.cy)
    frames = range(len(views)) if frames is None else frames
    masks = {}
    for f in frames:
        e = views.centres[f] - verts
        e /= np.linalg.norm(e, axis=1, keepdims=True)
        mu = np.einsum("ij,ij->i", normals, e)
        mu0 = normals @ views.sun[f]
        ok = (mu > settings.mu_min) & (mu0 > settings.mu0_min)
        ok &= seen_mask(pts, normals, views.R[f], views.centres[f] - centre, intr, raster, extent)
        ok &= lit_mask(pts, normals, views.sun[f], raster, extent)
        ff = np.full(n, f)
        u, v, _ = views.project(ff, verts)
        inside = (u >= 1) & (u < w - 1) & (v >= 1) & (v < h - 1)
        ok &= inside
        img = bilinear(stack, ff, u, v)
        lit_level = np.median(img[ok]) if ok.any() else 0.0
        ok &= img > settings.dark * lit_level
        if views.saturation is not None:
            ok &= img < views.saturation
        masks[f] = ok
    if not masks:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    order = list(masks)
    table = np.stack([masks[f] for f in order], axis=1)  # (n, frames)
    count = table.sum(axis=1)
    obs_v, obs_f = [], []
    rank = np.cumsum(table, axis=1) - 1  # rank of each qualifying frame among the vertex's frames
    for k, f in enumerate(order):
        sel = table[:, k]
        if settings.max_views and settings.max_views < table.shape[1]:
            # keep evenly spread ranks: r * max_views // count changes value exactly max_views times
            r = rank[:, k]
            c = np.maximum(count, 1)
            keep = (r * settings.max_views // c) != ((r - 1) * settings.max_views // c)
            sel = sel & (keep | (count <= settings.max_views))
        idx = np.nonzero(sel)[0]
        obs_v.append(idx)
        obs_f.append(np.full(len(idx), f))
    return np.concatenate(obs_v), np.concatenate(obs_f)


def anchors_for(verts, normals, points: np.ndarray | None, spacing: float, max_distance: float = 2.0):
    """(vertex index, offset along its normal in edge lengths) of each anchor point within
    ``max_distance`` edge lengths of a vertex (one per vertex: the nearest)."""
    if points is None or len(points) == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    from scipy.spatial import cKDTree

    dist, idx = cKDTree(verts).query(points, k=1)
    near = dist <= max_distance * spacing
    idx, pts = idx[near], points[near]
    d = np.einsum("ij,ij->i", pts - verts[idx], normals[idx]) / spacing
    # one anchor per vertex: the mean offset of the points nearest to it
    uniq, inv = np.unique(idx, return_inverse=True)
    mean = np.bincount(inv, weights=d) / np.bincount(inv)
    return uniq.astype(np.int64), mean


def refine(verts: np.ndarray, faces: np.ndarray, views: Views, law: str, anchors: np.ndarray | None = None,
           settings: Settings | None = None, roughness: float = 0.5, frames=None, fix_shape: bool = False,
           token=None, progress=None) -> Result:
    """Photoclinometric refinement of a mesh against frames (see the module docstring).

    Parameters
    ----------
    verts, faces : ndarray
        The starting mesh (model frame, the frame of ``views``).
    views : Views
        Frames, cameras and Sun directions.
    law : str
        Reflectance law (:data:`LAWS`).
    anchors : ndarray (k, 3), optional
        Points whose positions stereo measured (sparse SfM points): the low frequencies stay there.
    frames : sequence of int, optional
        The frames fitted (default all; the others can be held out for :func:`holdout_rms`).
    fix_shape : bool
        Fit only the albedo and the gains (the starting mesh's own residual, the baseline of the check).
    token : CancelToken, optional
        Checked at every residual evaluation.
    progress : callable, optional
        Called with one line per level.

    Returns
    -------
    Result
    """
    from scipy.optimize import least_squares

    s = settings or Settings()
    verts = np.asarray(verts, np.float64)
    faces = np.asarray(faces, np.int64)
    n0 = vertex_normals(verts, faces)
    spacing = mean_edge(verts, faces)
    anchor_idx, anchor_d = anchors_for(verts, n0, anchors, spacing)
    nv, nf = len(verts), len(views)
    x = np.zeros(2 * nv + nf)
    base_stack = np.asarray(views.images, np.float32)
    levels = (0,) if fix_shape else s.levels
    info, rms_start, problem = [], None, None
    for level in levels:
        stack = blur(base_stack, 2.0 ** level if level > 0 else 0.0)
        verts_now, normals_now = Problem(verts, faces, n0, views, stack, np.zeros(0, np.int64), np.zeros(0, np.int64),
                                         (anchor_idx, anchor_d), s, spacing, law, roughness, 1.0).surface(x[:nv])
        obs_v, obs_f = observations(verts_now, normals_now, views, stack, s, frames)
        if len(obs_v) == 0:
            raise ValueError("no vertex is seen and lit in any frame: nothing to refine")
        problem = Problem(verts, faces, n0, views, stack, obs_v, obs_f, (anchor_idx, anchor_d), s, spacing, law,
                          roughness, 4.0 ** level, token)
        if not np.any(x[2 * nv:]):  # first level: gains from the mean brightness ratio (albedo 1)
            model, image = problem.predicted(x)
            for f in np.unique(obs_f):
                sel = obs_f == f
                x[2 * nv + f] = np.log(max(image[sel].sum(), 1e-30) / max(model[sel].sum(), 1e-30))
        if rms_start is None:
            rms_start = problem.photometric_rms(x)
        fixed = np.zeros(len(x), bool)
        if fix_shape:
            fixed[:nv] = True
        seen = np.zeros(nf, bool)
        seen[np.unique(obs_f)] = True
        fixed[2 * nv:] |= ~seen  # gains of frames without observations are not free
        free = ~fixed
        x_fixed = x.copy()

        def full(y, _free=free, _base=x_fixed):
            out = _base.copy()
            out[_free] = y
            return out

        try:
            result = least_squares(lambda y, _p=problem: _p.residuals(full(y)), x[free],
                                   jac=lambda y, _p=problem, _free=free: _p.jacobian(full(y))[:, _free],
                                   method="trf", tr_solver="lsmr", loss="soft_l1", f_scale=s.loss_scale,
                                   max_nfev=s.max_nfev, x_scale=1.0, xtol=1e-8, ftol=1e-8, gtol=1e-8)
            y, nfev, status = result.x, result.nfev, result.status
        except ValueError as exc:
            # scipy's trust-region subspace step became non-finite (measured once, on the Steins model at
            # 40 deg, at the start of level 1): this level keeps the previous level's solution, and says so
            if "infs or NaNs" not in str(exc):
                raise
            y, nfev, status = x[free], 0, -100
        x = x_fixed.copy()
        x[free] = y
        rms = problem.photometric_rms(x)
        info.append({"level": int(level), "observations": int(len(obs_v)), "anchors": int(len(anchor_idx)),
                     "rms": rms, "nfev": int(nfev), "status": int(status),
                     **({"stopped": "non-finite trust-region step: the previous level's solution kept"}
                        if status == -100 else {})})
        if progress is not None:
            progress(f"level {level}: {len(obs_v)} observations, relative rms {rms:.4f} after {nfev} evaluations"
                     + (" (stopped: non-finite step, previous solution kept)" if status == -100 else ""))
    z, b, c = x[:nv], x[nv:2 * nv], x[2 * nv:]
    out_verts = verts + (z * spacing)[:, None] * n0
    return Result(vertices=out_verts, displacement_m=z * spacing, albedo=np.exp(b), gains=np.exp(c),
                  rms=info[-1]["rms"], rms_start=float(rms_start), observations=info[-1]["observations"],
                  levels=info)


def holdout_rms(verts: np.ndarray, faces: np.ndarray, albedo: np.ndarray, views: Views, law: str, frames,
                settings: Settings | None = None, roughness: float = 0.5) -> tuple[float, int]:
    """Relative rms brightness residual of a mesh and its albedo in frames it was not fitted to.

    Each held-out frame's gain is fitted in closed form (least squares of the brightness, the albedo
    fixed); returns (rms, observations). The observable check of the refinement: a shape that explains
    frames it never saw better than the stereo mesh does is a better shape, whatever the truth.
    """
    s = settings or Settings()
    verts = np.asarray(verts, np.float64)
    faces = np.asarray(faces, np.int64)
    normals = vertex_normals(verts, faces)
    stack = np.asarray(views.images, np.float32)
    obs_v, obs_f = observations(verts, normals, views, stack, s, frames)
    if len(obs_v) == 0:
        return float("nan"), 0
    xv, nvv = verts[obs_v], normals[obs_v]
    u, v, _ = views.project(obs_f, xv)
    image = bilinear(stack, obs_f, u, v)
    e = views.centres[obs_f] - xv
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    sun = views.sun[obs_f]
    model = albedo[obs_v] * reflectance(law, np.einsum("ij,ij->i", nvv, sun), np.einsum("ij,ij->i", nvv, e),
                                        np.einsum("ij,ij->i", sun, e), roughness)
    res = np.empty(len(obs_v))
    for f in np.unique(obs_f):
        sel = obs_f == f
        gain = float(model[sel] @ image[sel] / max(model[sel] @ model[sel], 1e-300))
        scale = float(np.median(image[sel])) or 1.0
        res[sel] = (image[sel] - gain * model[sel]) / scale
    return float(np.sqrt(np.mean(res**2))), int(len(obs_v))
