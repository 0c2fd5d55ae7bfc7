"""Quick-look of a multiple system: each body its own surface; the secondary's shadow on the primary."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("moderngl")

from pipeline.render.images import body_number  # noqa: E402
from pipeline.render.quicklook import QuickLookBody, QuickLookFrame, QuickLookRenderer  # noqa: E402

SIZE, FOCAL = 128, 300.0


def sphere(radius: float, level: int = 4):
    import trimesh

    s = trimesh.creation.icosphere(level)
    return np.asarray(s.vertices) * radius, np.asarray(s.faces)


def camera(position):
    """Camera at ``position`` looking at the origin, +x right (OpenCV axes), as R_body_from_cam columns."""
    z = -np.asarray(position, dtype=np.float64) / np.linalg.norm(position)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def render(renderer, moon_pos, sun):
    cam = np.array([0.0, -6000.0, 0.0])
    frame = QuickLookFrame(cam, camera(cam), np.asarray(sun, dtype=np.float64), ((np.asarray(moon_pos), np.eye(3)),))
    radiance, alpha = renderer.render(frame, SIZE, SIZE, FOCAL, SIZE / 2, SIZE / 2, "lommel_seeliger", 1.2, 0.5)
    return radiance, body_number(renderer.body_index, alpha)


@pytest.fixture(scope="module")
def meshes():
    return sphere(390.0), sphere(80.0, 3)


def test_each_body_has_its_own_albedo(meshes):
    (pv, pf), (mv, mf) = meshes
    fluxes = {}
    for w in (1.2, 2.4):  # Lommel-Seeliger radiance is linear in the single-scattering albedo
        r = QuickLookRenderer(pv, pf, secondaries=[QuickLookBody(mv, mf, "lommel_seeliger", w, 0.5)])
        try:
            radiance, index = render(r, (1190.0, 0.0, 0.0), (0.0, -1.0, 0.0))  # phase 0: all lit
        finally:
            r.release()
        fluxes[w] = (radiance[index == 1].sum(), radiance[index == 2].sum(), (index == 2).sum())
    assert fluxes[1.2][2] > 30  # the moon: ~50 px (8 px across)
    assert fluxes[2.4][1] == pytest.approx(2.0 * fluxes[1.2][1], rel=1e-5)  # the moon twice as bright
    assert fluxes[2.4][0] == pytest.approx(fluxes[1.2][0], rel=1e-6)  # the primary unchanged


def test_secondary_casts_its_shadow_on_the_primary(meshes):
    (pv, pf), (mv, mf) = meshes
    r = QuickLookRenderer(pv, pf, secondaries=[QuickLookBody(mv, mf, "lommel_seeliger", 1.2, 0.5)])
    try:
        sun = np.array([1.0, -1.0, 0.0]) / np.sqrt(2.0)  # phase 45 deg
        lit, index_lit = render(r, (-1190.0 * sun[1], 1190.0 * sun[0], 0.0), sun)  # moon beside, off the Sun line
        shadowed, index_sh = render(r, 1190.0 * sun, sun)  # moon between the Sun and the primary
    finally:
        r.release()
    # the moon is in view in both (off the boresight: the near plane is set by depth, not by distance)
    assert (index_lit == 2).sum() > 20 and (index_sh == 2).sum() > 20
    primary_lit = lit[index_lit == 1].sum()
    primary_sh = shadowed[(index_sh == 1)].sum()
    # the moon's shadow (radius 80 m on a 390 m body) removes a few % of the primary's light: (80/390)^2 ~ 4 %
    # of the disc's cross-section, seen obliquely; the moon is beside the primary in the image, not in front
    assert 0.90 < primary_sh / primary_lit < 0.995, primary_sh / primary_lit
    # and the shadow is a dark patch on the lit side: pixels of the primary that go from lit to dark
    darkened = (index_sh == 1) & (index_lit == 1) & (shadowed < 0.05 * lit) & (lit > 0.2 * lit.max())
    assert darkened.sum() >= 10
