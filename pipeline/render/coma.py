"""Analytic dust coma and ray-marched jets added to a rendered frame (pure numpy/numba, float64, no GUI).

Model
-----
* **Brightness from Afρ** (A'Hearn et al. 1984, AJ 89, 579, eq. 1): for a coma flux ``F_c`` inside a
  circular aperture of radius ρ at geocentric distance Δ, heliocentric distance ``r_h`` [au] and solar flux
  ``F_sun`` at 1 au, ``Afρ = (2 Δ r_h)² / ρ · F_c / F_sun`` (Δ and ρ in the same length unit; Afρ in that
  unit). Hence ``F_c = E_sun(r_h) · Afρ · ρ / (4 Δ²)`` with ``E_sun(r_h) = F_sun / r_h²`` the irradiance at the
  comet. A steady-state coma (number density ``n ∝ 1/r²``, column density ``∝ 1/ρ``) whose aperture flux grows
  as ρ has the surface radiance ``L(ρ) = E_sun · Afρ / (8 π ρ)``: frames carry radiance per unit solar
  irradiance [sr⁻¹] (see :mod:`pipeline.render.sensor`), so the coma adds ``Afρ / (8 π ρ)`` there, the Sun's
  ``1/r_h²`` being applied by the compose stage for the nucleus and the coma alike. ``Afρ`` is the value at
  the observation's ``r_h`` (no heliocentric scaling is assumed).
* **Exact line of sight.** The emissivity is ``j = Afρ / (8 π²) / r²`` per unit length (its integral over a
  whole line at impact parameter ρ is ``Afρ / (8 π ρ)``); the integral from the camera (which may sit inside
  the coma, as in a fly-by) along the ray ``x = c + s d`` is analytic:
  ``∫ ds / r² = [atan((s - s₀) / b)] / b`` with ``s₀ = -c·d`` and ``b`` the ray's impact parameter.
  It is cut at the nucleus surface where the ray hits the body (the truth mesh ray-cast at the pixel
  centre), and the part inside the nucleus' shadow is removed: the shadow is the cylinder of the
  volume-equivalent sphere behind the nucleus from the Sun (umbra of a Sun at infinity; penumbra ignored).
* **Phase function.** ``coma.afrho`` is A(0°)fρ; the coma is rendered with A(θ)fρ = A(0°)fρ · Φ(θ)/Φ(0°),
  θ the phase angle, which is the same for every point of a ray (Sun at infinity). ``none``: Φ = 1;
  ``henyey_greenstein``: the HG function of the scattering angle π - θ with asymmetry g (> 0 forward).
* **Optical depth.** A = 4 p (p the geometric albedo of the grains, ``coma.dust_albedo``) and f the filling
  factor give the cross-section column ``τ(ρ) = fρ / (2 ρ)`` for a whole line, so ``τ = fρ / (2π) ∫ ds/r²``
  along any segment with ``fρ = Afρ / (4 p)``. The nucleus is dimmed by ``exp(-(τ_in + τ_out))``: τ_out from
  the surface to the camera, τ_in from the surface towards the Sun (jets included in both). The coma's own
  brightness is optically thin (no self-extinction); that holds while τ ≪ 1, which :func:`apply_coma` reports.
* **Jets**: cones of extra density from surface sources fixed in the body frame, so they turn
  with the nucleus through the scene's body-fixed geometry (camera and Sun in the body frame per frame,
  :mod:`pipeline.scene.compute` with the rotation of :mod:`pipeline.scene.attitude`). A jet of strength s puts
  s times the isotropic coma's production into its cone (apex at the source on the volume-equivalent sphere,
  axis radial, half-angle = opening angle / 2, solid angle Ω): ``n_jet = s · (4π/Ω) · n_coma`` inside.
  Straight cones: the winding by rotation during the dust's flight time is not modelled. Since the density
  in a cone is the coma's 1/r² times a constant, ``jet_method = "exact"`` integrates it in closed form over the
  ray's interval inside the cone (a quadratic), outside the sources' sphere and the shadow
  (:func:`jet_columns_exact`); ``"march"`` ray-marches it (numba), sampling the ray uniformly in
  ``φ = atan((s - s₀)/b)``, which makes ``ds/r² = dφ/b`` exact and the integrand bounded (the cone's
  indicator) but leaves steps of one sample's weight where a ray grazes a cone.
"""

from __future__ import annotations

import math

import numpy as np

AU_M = 149_597_870_700.0  # IAU 2012 (the same constant as pipeline.render.photometry)
AFRHO_REFERENCE = "A'Hearn et al. 1984, AJ 89, 579 (eq. 1)"
PHASE_FUNCTIONS = ("none", "henyey_greenstein")
THIN_TAU = 0.1  # above this optical depth the optically thin coma brightness is flagged in the report


def phase_ratio(phase_rad, kind: str, g: float = 0.0):
    """Φ(θ)/Φ(0°) of the dust at phase angle θ [rad] (scalar or array).

    Henyey–Greenstein in the scattering angle Θ = π - θ: ``p(Θ) = (1 - g²) / (1 + g² - 2 g cos Θ)^{3/2}``.
    """
    theta = np.asarray(phase_rad, dtype=np.float64)
    if kind == "none":
        return np.ones_like(theta)
    if kind == "henyey_greenstein":
        def hg(cos_scatter):
            return (1.0 - g * g) / (1.0 + g * g - 2.0 * g * cos_scatter) ** 1.5

        return hg(-np.cos(theta)) / hg(-1.0)
    raise ValueError(f"coma.phase_function = {kind!r}: expected one of {', '.join(PHASE_FUNCTIONS)}")


def segment_column(b, s0, s1, s2):
    """``∫_{s1}^{s2} ds / (b² + (s - s0)²)`` [1/m], elementwise; ``s2`` may be +inf.

    Written as ``atan2(b (s2 - s1), b² + (s1 - s0)(s2 - s0)) / b`` (the difference of two arctangents in
    one call), which stays exact as ``b → 0`` and for long segments far from the nucleus.
    """
    b, s0, s1, s2 = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (b, s0, s1, s2)))
    b = np.maximum(b, 1e-300)
    out = np.zeros(b.shape)
    ok = s2 > s1
    fin = ok & np.isfinite(s2)
    inf = ok & ~np.isfinite(s2)
    out[fin] = np.arctan2(b[fin] * (s2[fin] - s1[fin]), b[fin] ** 2 + (s1[fin] - s0[fin]) * (s2[fin] - s0[fin])) / b[fin]
    out[inf] = np.arctan2(b[inf], s1[inf] - s0[inf]) / b[inf]
    return out


def pixel_rays(R_cam_from_body: np.ndarray, width: int, height: int, focal_px: float) -> np.ndarray:
    """Unit ray directions (H, W, 3) in the body frame through the pixel centres (OpenCV camera axes)."""
    u = (np.arange(width, dtype=np.float64) + 0.5 - width / 2.0) / focal_px
    v = (np.arange(height, dtype=np.float64) + 0.5 - height / 2.0) / focal_px
    d = np.empty((height, width, 3))
    d[..., 0], d[..., 1], d[..., 2] = u[None, :], v[:, None], 1.0
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    return d @ np.asarray(R_cam_from_body, dtype=np.float64)  # rows: v_body = R^T v_cam


def shadow_interval(c: np.ndarray, d: np.ndarray, sun: np.ndarray, radius: float):
    """Ray parameters [q1, q2] inside the shadow cylinder (radius ``radius`` behind the nucleus from the
    Sun), per ray; empty intervals have q2 <= q1."""
    cs = c @ sun
    ds = d @ sun
    cp = c - cs * sun
    dp = d - ds[..., None] * sun
    a = np.einsum("...i,...i->...", dp, dp)
    bh = dp @ cp
    cc = cp @ cp - radius * radius
    disc = bh * bh - a * cc
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(np.maximum(disc, 0.0))
        q1 = np.where(a > 0, (-bh - root) / a, -np.inf if cc < 0 else np.inf)
        q2 = np.where(a > 0, (-bh + root) / a, np.inf if cc < 0 else -np.inf)
        q1 = np.where(disc > 0, q1, np.inf)
        q2 = np.where(disc > 0, q2, -np.inf)
        # behind the nucleus: c.sun + s d.sun < 0
        limit = -cs / np.where(ds == 0, np.nan, ds)
    behind_from = np.where(ds < 0, limit, np.where(ds > 0, -np.inf, -np.inf if cs < 0 else np.inf))
    behind_to = np.where(ds > 0, limit, np.where(ds < 0, np.inf, np.inf if cs < 0 else -np.inf))
    return np.maximum(q1, behind_from), np.minimum(q2, behind_to)


def jet_axes(jets) -> np.ndarray:
    """Unit axes (n, 3) of the jets in the body frame from their planetocentric latitude and longitude."""
    out = np.zeros((len(jets), 3))
    for i, j in enumerate(jets):
        out[i] = (math.cos(j.latitude) * math.cos(j.longitude), math.cos(j.latitude) * math.sin(j.longitude),
                  math.sin(j.latitude))
    return out


def jet_weights(jets) -> np.ndarray:
    """``s · 4π/Ω`` per jet: the density factor inside the cone over the isotropic coma's."""
    out = np.zeros(len(jets))
    for i, j in enumerate(jets):
        omega = 2.0 * math.pi * (1.0 - math.cos(0.5 * j.opening_angle))
        out[i] = j.strength * 4.0 * math.pi / omega
    return out


def _march_kernel():
    from numba import njit

    @njit(cache=True)
    def march(c, d, s_start, s_end, sun, radius, axes, cos_half, weights, samples):  # pragma: no cover - numba
        n = d.shape[0]
        lit = np.zeros(n)
        total = np.zeros(n)
        n_jets = axes.shape[0]
        for k in range(n):
            cx, cy, cz = c[k, 0], c[k, 1], c[k, 2]
            dx, dy, dz = d[k, 0], d[k, 1], d[k, 2]
            s0 = -(cx * dx + cy * dy + cz * dz)
            b = math.sqrt(max(cx * cx + cy * cy + cz * cz - s0 * s0, 1e-300))
            phi_a = math.atan2(s_start[k] - s0, b)
            end = s_end[k]
            phi_b = 0.5 * math.pi if end == np.inf else math.atan2(end - s0, b)
            if phi_b <= phi_a:
                continue
            step = (phi_b - phi_a) / samples
            acc_lit = 0.0
            acc = 0.0
            for i in range(samples):
                s = s0 + b * math.tan(phi_a + (i + 0.5) * step)
                px, py, pz = cx + s * dx, cy + s * dy, cz + s * dz
                r = math.sqrt(px * px + py * py + pz * pz)
                if r < radius:
                    continue
                g = 0.0
                for j in range(n_jets):
                    ax, ay, az = axes[j, 0], axes[j, 1], axes[j, 2]
                    qx, qy, qz = px - radius * ax, py - radius * ay, pz - radius * az
                    qn = math.sqrt(qx * qx + qy * qy + qz * qz)
                    if qn > 0 and (qx * ax + qy * ay + qz * az) >= cos_half[j] * qn:
                        g += weights[j]
                if g == 0.0:
                    continue
                acc += g
                ps = px * sun[0] + py * sun[1] + pz * sun[2]
                if not (ps < 0.0 and r * r - ps * ps < radius * radius):  # outside the shadow cylinder
                    acc_lit += g
            lit[k] = acc_lit * step / b
            total[k] = acc * step / b
        return lit, total

    return march


_MARCH = None


def jet_columns(origins, directions, s_start, s_end, sun, radius: float, jets, samples: int):
    """Ray-marched ``∫ g(x) ds / r²`` of the jets over [s_start, s_end] per ray [1/m]: (lit part, all).

    ``origins`` and ``directions`` are (N, 3) (or one origin for all), ``g`` the sum of the jets' density
    factors :func:`jet_weights` where a point is inside a cone; ``samples`` points per ray, uniform in φ.
    """
    global _MARCH
    if _MARCH is None:
        _MARCH = _march_kernel()
    d = np.ascontiguousarray(np.asarray(directions, np.float64).reshape(-1, 3))
    c = np.ascontiguousarray(np.broadcast_to(np.asarray(origins, np.float64).reshape(-1, 3), d.shape))
    n = len(d)
    start = np.ascontiguousarray(np.broadcast_to(np.asarray(s_start, np.float64).ravel(), (n,)))
    end = np.ascontiguousarray(np.broadcast_to(np.asarray(s_end, np.float64).ravel(), (n,)))
    axes = jet_axes(jets)
    cos_half = np.array([math.cos(0.5 * j.opening_angle) for j in jets], dtype=np.float64)
    return _MARCH(c, d, start, end, np.asarray(sun, np.float64), float(radius), axes, cos_half, jet_weights(jets),
                  int(samples))


def _interval_column(b, s0, lo, hi):
    """``∫_lo^hi ds / (b² + (s - s0)²)`` of possibly empty intervals (0 where hi <= lo)."""
    return segment_column(b, s0, lo, np.maximum(hi, lo))


def cone_interval(origins, directions, apex, axis, cos_half):
    """The ray parameters [t1, t2] inside a cone (one nappe, half-angle < 90 deg), per ray; empty: t2 <= t1.

    ``(x - apex)·axis >= cos_half |x - apex|`` along ``x = o + s d`` is a quadratic inequality intersected
    with the nappe's half-space; the cone is convex, so the result is one interval.
    """
    w = origins - apex
    du, wu = directions @ axis, w @ axis
    c2 = cos_half * cos_half
    a2 = du * du - c2
    a1 = 2.0 * (du * wu - c2 * np.einsum("...i,...i->...", directions, w))
    a0 = wu * wu - c2 * np.einsum("...i,...i->...", w, w)
    disc = a1 * a1 - 4.0 * a2 * a0
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(np.maximum(disc, 0.0))
        q = -0.5 * (a1 + np.copysign(root, a1))  # stable roots q/a2 and a0/q
        r1, r2 = q / a2, a0 / q
        lo_r, hi_r = np.minimum(r1, r2), np.maximum(r1, r2)
        # the nappe: wu + s du >= 0
        h = -wu / du
    nappe_lo = np.where(du > 0, h, np.where(du < 0, -np.inf, np.where(wu >= 0, -np.inf, np.inf)))
    nappe_hi = np.where(du < 0, h, np.where(du > 0, np.inf, np.where(wu >= 0, np.inf, -np.inf)))
    inf = np.full(np.shape(a2), np.inf)
    between = a2 < 0  # the quadratic is >= 0 between its roots
    # a2 > 0: >= 0 outside the roots; the nappe half-line keeps one side (the other is the opposite nappe)
    t1 = np.where(between, lo_r, np.where(nappe_lo > -np.inf, np.maximum(hi_r, nappe_lo), -inf))
    t2 = np.where(between, hi_r, np.where(nappe_lo > -np.inf, inf, np.minimum(lo_r, nappe_hi)))
    no_root = ~(disc >= 0) | ~np.isfinite(lo_r) | ~np.isfinite(hi_r)
    # no real root: a2 < 0 never inside; a2 > 0 always inside the double cone (the nappe selects half)
    t1 = np.where(no_root, np.where(between, inf, nappe_lo), t1)
    t2 = np.where(no_root, np.where(between, -inf, nappe_hi), t2)
    t1, t2 = np.maximum(t1, nappe_lo), np.minimum(t2, nappe_hi)
    return t1, t2


def jet_columns_exact(origins, directions, s_start, s_end, sun, radius: float, jets):
    """Exact ``∫ g(x) ds / r²`` of the jets over [s_start, s_end] per ray [1/m]: (lit part, all).

    The density inside a cone is the coma's 1/r² times a constant (:func:`jet_weights`), so each jet's column is
    the arctangent integral over the ray's interval inside the cone, outside the sphere of the sources and (for
    the lit part) outside the shadow cylinder, by inclusion–exclusion of intervals.
    """
    d = np.asarray(directions, np.float64).reshape(-1, 3)
    o = np.broadcast_to(np.asarray(origins, np.float64).reshape(-1, 3), d.shape)
    n = len(d)
    lo = np.broadcast_to(np.asarray(s_start, np.float64).ravel(), (n,))
    hi = np.broadcast_to(np.asarray(s_end, np.float64).ravel(), (n,))
    sun = np.asarray(sun, np.float64)
    s0 = -np.einsum("ij,ij->i", o, d)
    b = np.sqrt(np.maximum(np.einsum("ij,ij->i", o, o) - s0 * s0, 0.0))
    half = np.sqrt(np.maximum(radius * radius - b * b, 0.0))
    inside = b < radius
    e1, e2 = np.where(inside, s0 - half, np.inf), np.where(inside, s0 + half, -np.inf)  # within the sphere
    if radius > 0:
        q1, q2 = _shadow_interval_rays(o, d, sun, radius)
    else:
        q1, q2 = np.full(n, np.inf), np.full(n, -np.inf)
    lit, total = np.zeros(n), np.zeros(n)
    for axis, weight, jet in zip(jet_axes(jets), jet_weights(jets), jets):
        t1, t2 = cone_interval(o, d, radius * axis, axis, math.cos(0.5 * jet.opening_angle))
        a, z = np.maximum(t1, lo), np.minimum(t2, hi)  # the cone within the segment
        full = _interval_column(b, s0, a, z)
        in_sphere = _interval_column(b, s0, np.maximum(a, e1), np.minimum(z, e2))
        dark = _interval_column(b, s0, np.maximum(a, q1), np.minimum(z, q2))
        both = _interval_column(b, s0, np.maximum.reduce([a, e1, q1]), np.minimum.reduce([z, e2, q2]))
        total += weight * (full - in_sphere)
        lit += weight * (full - in_sphere - dark + both)
    return np.maximum(lit, 0.0), np.maximum(total, 0.0)


def _shadow_interval_rays(o, d, sun, radius):
    """:func:`shadow_interval` for one origin per ray (N, 3)."""
    cs, ds = o @ sun, d @ sun
    cp, dp = o - cs[:, None] * sun, d - ds[:, None] * sun
    a = np.einsum("ij,ij->i", dp, dp)
    bh = np.einsum("ij,ij->i", dp, cp)
    cc = np.einsum("ij,ij->i", cp, cp) - radius * radius
    disc = bh * bh - a * cc
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(np.maximum(disc, 0.0))
        q1 = np.where(a > 0, (-bh - root) / a, np.where(cc < 0, -np.inf, np.inf))
        q2 = np.where(a > 0, (-bh + root) / a, np.where(cc < 0, np.inf, -np.inf))
        q1, q2 = np.where(disc >= 0, q1, np.inf), np.where(disc >= 0, q2, -np.inf)
        limit = -cs / ds
    behind_from = np.where(ds < 0, limit, np.where((ds == 0) & (cs >= 0), np.inf, -np.inf))
    behind_to = np.where(ds > 0, limit, np.where((ds == 0) & (cs >= 0), -np.inf, np.inf))
    return np.maximum(q1, behind_from), np.minimum(q2, behind_to)


def _raster_kernel():
    from numba import njit

    @njit(cache=True)
    def raster(u, v, z, faces, x0, y0, x1, y1, depth):  # pragma: no cover - numba
        for t in range(faces.shape[0]):
            a, b, cidx = faces[t, 0], faces[t, 1], faces[t, 2]
            if z[a] <= 0 or z[b] <= 0 or z[cidx] <= 0:
                continue
            ua, va, ub, vb, uc, vc = u[a], v[a], u[b], v[b], u[cidx], v[cidx]
            area = (ub - ua) * (vc - va) - (vb - va) * (uc - ua)
            if area == 0.0:
                continue
            lo_x = max(x0, int(math.floor(min(ua, ub, uc) - 0.5)))
            hi_x = min(x1 - 1, int(math.ceil(max(ua, ub, uc) - 0.5)))
            lo_y = max(y0, int(math.floor(min(va, vb, vc) - 0.5)))
            hi_y = min(y1 - 1, int(math.ceil(max(va, vb, vc) - 0.5)))
            for py in range(lo_y, hi_y + 1):
                yc = py + 0.5
                for px in range(lo_x, hi_x + 1):
                    xc = px + 0.5
                    w0 = ((ub - xc) * (vc - yc) - (vb - yc) * (uc - xc)) / area
                    w1 = ((uc - xc) * (va - yc) - (vc - yc) * (ua - xc)) / area
                    w2 = 1.0 - w0 - w1
                    if w0 < 0 or w1 < 0 or w2 < 0:
                        continue
                    inv = w0 / z[a] + w1 / z[b] + w2 / z[cidx]  # 1/z is linear in screen space
                    zz = 1.0 / inv
                    if zz < depth[py, px]:
                        depth[py, px] = zz
        return depth

    return raster


_RASTER = None


def nucleus_depth(vertices, faces, cam_pos, R_cam_from_body, focal_px: float, width: int, height: int,
                  window=None) -> np.ndarray:
    """Distance [m] along each pixel-centre ray to the truth mesh (+inf where the ray misses it).

    A z-buffer of the mesh at the pixel centres (perspective-correct depth), inside ``window`` (x0, y0, x1,
    y1) when given (the render window holds every body pixel).
    """
    global _RASTER
    if _RASTER is None:
        _RASTER = _raster_kernel()
    cam = (np.asarray(vertices, np.float64) - np.asarray(cam_pos, np.float64)) @ np.asarray(R_cam_from_body).T
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(z > 0, focal_px * cam[:, 0] / z + width / 2.0, 0.0)
        v = np.where(z > 0, focal_px * cam[:, 1] / z + height / 2.0, 0.0)
    x0, y0, x1, y1 = (0, 0, width, height) if window is None else (
        max(0, int(window[0])), max(0, int(window[1])), min(width, int(math.ceil(window[2]))),
        min(height, int(math.ceil(window[3]))))
    depth = np.full((height, width), np.inf)
    _RASTER(u, v, z, np.ascontiguousarray(faces, dtype=np.int64), x0, y0, x1, y1, depth)
    xs = (np.arange(width) + 0.5 - width / 2.0) / focal_px
    ys = (np.arange(height) + 0.5 - height / 2.0) / focal_px
    stretch = np.sqrt(1.0 + xs[None, :] ** 2 + ys[:, None] ** 2)  # ray length per unit camera z
    return depth * stretch


def _jets(coma, origins, directions, s_start, s_end, sun, radius):
    """The jets' columns (lit, all) by ``coma.jet_method``: exact intervals, or the numba ray-march."""
    if coma.jet_method == "march":
        return jet_columns(origins, directions, s_start, s_end, sun, radius, list(coma.jets), coma.jet_samples)
    return jet_columns_exact(origins, directions, s_start, s_end, sun, radius, list(coma.jets))


def coma_frame(coma, cam_pos, R_cam_from_body, sun_dir, radius: float, focal_px: float, width: int, height: int,
               depth=None, alpha=None) -> dict:
    """The coma of one frame: radiance per unit solar irradiance [sr⁻¹] and the nucleus' transmission.

    Parameters
    ----------
    coma : pipeline.project.schema.Coma
        The ``[coma]`` section (SI values).
    cam_pos, R_cam_from_body, sun_dir : array_like
        Camera position [m], rotation body -> camera (OpenCV axes) and unit direction to the Sun, all in the
        body-fixed frame (so the jets turn with the nucleus).
    radius : float
        Volume-equivalent radius of the nucleus [m]: shadow cylinder and jet sources; 0 for a pure coma.
    depth : ndarray, optional
        Distance along each pixel ray to the nucleus surface (+inf: no hit), :func:`nucleus_depth`.
    alpha : ndarray, optional
        Rendered coverage of the nucleus per pixel: coma behind a partly covered pixel counts for (1 - alpha).

    Returns
    -------
    dict
        ``radiance`` (H, W) coma radiance per unit irradiance, ``transmission`` (H, W) exp(-τ) of the
        nucleus (1 where it is not seen), ``tau_max`` the largest τ on the nucleus, ``phase_ratio``.
    """
    c = np.asarray(cam_pos, dtype=np.float64)
    sun = np.asarray(sun_dir, dtype=np.float64)
    sun = sun / np.linalg.norm(sun)
    d = pixel_rays(R_cam_from_body, width, height, focal_px)
    s0 = -(d @ c)
    b = np.sqrt(np.maximum(c @ c - s0 * s0, 0.0))
    shape = (height, width)
    depth = np.full(shape, np.inf) if depth is None else np.asarray(depth, np.float64)
    alpha = np.zeros(shape) if alpha is None else np.clip(np.asarray(alpha, np.float64), 0.0, 1.0)
    seen = np.isfinite(depth)
    # where the ray touches the nucleus: cut at the surface; a limb pixel covered in part whose centre
    # misses is cut at the ray's closest approach to the centre (where its limb is)
    cut = np.where(seen, depth, np.where(alpha > 0, np.maximum(s0, 0.0), np.inf))
    zero = np.zeros(shape)
    front = segment_column(b, s0, zero, cut)
    back = segment_column(b, s0, cut, np.full(shape, np.inf))
    if radius > 0:
        q1, q2 = shadow_interval(c, d, sun, radius)
        q1 = np.maximum(q1, 0.0)
        front_dark = segment_column(b, s0, q1, np.minimum(q2, cut))
        back_dark = segment_column(b, s0, np.maximum(q1, cut), q2)
    else:
        front_dark = back_dark = zero
    # coma behind a partly covered pixel is seen through its uncovered part only
    cover = np.where(seen, np.maximum(alpha, 0.0), alpha)
    lit = (front - front_dark) + (1.0 - cover) * (back - back_dark)
    jets = list(coma.jets)
    jet_front = np.zeros(shape)
    if jets:  # ray-marched, split at the cut like the analytic part
        flat = d.reshape(-1, 3)
        lit_front, jet_front = (x.reshape(shape) for x in _jets(coma, c, flat, 0.0, cut, sun, radius))
        lit = lit + lit_front
        behind = np.isfinite(cut) & (cover < 1.0)
        if behind.any():
            lit_back, _ = _jets(coma, c, d[behind], cut[behind], np.inf, sun, radius)
            lit[behind] += (1.0 - cover[behind]) * lit_back
    phase = np.arccos(np.clip(-(d @ sun), -1.0, 1.0))  # angle Sun - dust - camera, the same along a ray
    ratio = phase_ratio(phase, coma.phase_function, coma.hg_g)
    radiance = coma.afrho / (8.0 * math.pi**2) * ratio * lit
    k_tau = coma.afrho / (4.0 * coma.dust_albedo) / (2.0 * math.pi)  # fρ / (2π)
    transmission = np.ones(shape)
    tau_max = 0.0
    on = np.isfinite(cut)
    if on.any():
        hit = c + cut[on][:, None] * d[on]  # surface point (or limb point) of each nucleus pixel
        hs = hit @ sun
        b_in = np.sqrt(np.maximum(np.einsum("ij,ij->i", hit, hit) - hs * hs, 0.0))
        tau_in = segment_column(b_in, -hs, 0.0, np.inf)
        if jets:
            tau_in = tau_in + _jets(coma, hit, np.broadcast_to(sun, hit.shape), 0.0, np.inf, sun, radius)[1]
        tau = k_tau * (front[on] + jet_front[on] + tau_in)
        transmission[on] = np.exp(-tau)
        tau_max = float(tau.max())
    return {"radiance": radiance, "transmission": transmission, "tau_max": tau_max,
            "phase_ratio": float(np.median(ratio))}


def apply_coma(radiance, alpha, model, arrays: dict, k: int, mesh, window) -> tuple[np.ndarray, dict]:
    """Nucleus radiance (float64) dimmed by the coma in front, plus the coma: the frame the sensor sees.

    Order (docs/render.md): nucleus radiance -> coma (this) -> optics -> sensor.
    """
    import time

    start, cpu = time.perf_counter(), time.process_time()
    inst = model.instrument
    focal_px = inst.focal_length / inst.pixel_pitch
    R = np.asarray(arrays["R_cam_from_body"][k], np.float64)
    pos = np.asarray(arrays["cam_pos_body_m"][k], np.float64)
    depth = None
    if mesh is not None and alpha.any():
        depth = nucleus_depth(mesh[0], mesh[1], pos, R, focal_px, inst.width, inst.height, window)
    out = coma_frame(model.coma, pos, R, arrays["sun_dir_body"][k], model.body.diameter / 2.0, focal_px,
                     inst.width, inst.height, depth=depth, alpha=alpha)
    frame = radiance.astype(np.float64) * out["transmission"] + out["radiance"]
    facts = {"coma_s": time.perf_counter() - start, "coma_cpu_s": time.process_time() - cpu,
             "coma_tau_max": out["tau_max"], "coma_phase_ratio": out["phase_ratio"],
             "coma_share": float(out["radiance"].sum() / max(frame.sum(), 1e-300)),
             "coma_rh_au": float(np.linalg.norm(arrays["body_r_m"][k])) / AU_M}
    return frame, facts


def coma_summary(results: list[dict]) -> dict:
    """The compose stage's summary of the coma over its frames (cost per frame measured in each)."""
    rows = [r for r in results if "coma_s" in r]
    if not rows:
        return {}
    return {"coma_cost_s_per_frame": sum(r["coma_s"] for r in rows) / len(rows),
            "coma_cpu_s_per_frame": sum(r["coma_cpu_s"] for r in rows) / len(rows),
            "coma_tau_max": max(r["coma_tau_max"] for r in rows),
            "coma_share_mean": sum(r["coma_share"] for r in rows) / len(rows),
            "coma_rh_au_min": min(r.get("coma_rh_au", math.nan) for r in rows),
            "coma_rh_au_max": max(r.get("coma_rh_au", math.nan) for r in rows)}


def report_text(coma, summary: dict) -> str:
    """One line of the compose report: what the coma added and what it cost per frame."""
    jets = len(coma.jets)
    text = (f"Afρ = {coma.afrho:g} m (A(0°)fρ; {AFRHO_REFERENCE}), phase function {coma.phase_function}"
            + (f" (g = {coma.hg_g:g})" if coma.phase_function == "henyey_greenstein" else "")
            + f", {jets} jet{'s' if jets != 1 else ''}")
    if "coma_cost_s_per_frame" not in summary:
        return text + "; cost not recorded (entry from an older version)"
    lo, hi = summary.get("coma_rh_au_min"), summary.get("coma_rh_au_max")
    if lo is not None and hi is not None:  # the Sun's 1/r_h² is applied by the compose stage
        text += f" at r_h = {lo:.3f} au" if abs(hi - lo) < 5e-4 else f" at r_h = {lo:.3f} - {hi:.3f} au"
    text += (f"; {100 * summary['coma_share_mean']:.1f} % of the light in a frame on average, nucleus "
             f"optical depth up to τ = {summary['coma_tau_max']:.3g} (dimmed by exp(-τ)); cost "
             f"{summary['coma_cost_s_per_frame']:.3g} s per frame ({summary['coma_cpu_s_per_frame']:.3g} CPU-s)")
    if summary["coma_tau_max"] > THIN_TAU:
        text += (f". WARNING: τ > {THIN_TAU:g} near the nucleus: the coma's own brightness is computed optically "
                 "thin (no self-extinction, single scattering) and is overestimated there")
    return text
