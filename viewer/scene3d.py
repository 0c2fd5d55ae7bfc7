"""Geometry of the 3D fly-by view as pyvista meshes (no Qt).

Everything is drawn in ICRF axes centred on the body (metres): the truth shape
rotated into its orientation at a frame, the spacecraft trajectory, camera
frusta (apex at the camera, far corners at the body distance), the Sun
direction and the body's axes.
"""

from __future__ import annotations

import numpy as np


def faces_to_vtk(faces: np.ndarray) -> np.ndarray:
    """Triangle index array (N, 3) -> VTK cell array ``[3, a, b, c, ...]``."""
    faces = np.asarray(faces, dtype=np.int64)
    return np.column_stack([np.full(len(faces), 3, dtype=np.int64), faces]).ravel()


def truth_mesh(vertices: np.ndarray, faces: np.ndarray):
    """The truth shape in body-fixed axes (pyvista ``PolyData``)."""
    import pyvista as pv

    return pv.PolyData(np.asarray(vertices, dtype=np.float64), faces_to_vtk(faces))


def body_matrix(arrays: dict, k: int) -> np.ndarray:
    """4x4 transform body-fixed -> ICRF at frame ``k`` (for an actor's user matrix)."""
    m = np.eye(4)
    m[:3, :3] = np.asarray(arrays["R_body_from_icrf"][k]).T
    return m


def trajectory(arrays: dict):
    """Polyline of the camera positions relative to the body (ICRF)."""
    import pyvista as pv

    points = np.asarray(arrays["rel_r_m"], dtype=np.float64)
    if len(points) < 2:
        return pv.PolyData(points)
    return pv.lines_from_points(points)


def frustum_points(arrays: dict, k: int, instrument, length: float | None = None) -> np.ndarray:
    """Apex and the four far corners of frame ``k``'s view frustum, ICRF (5, 3)."""
    pos = np.asarray(arrays["rel_r_m"][k], dtype=np.float64)
    R = np.asarray(arrays["R_cam_from_icrf"][k])  # ICRF -> camera (+z boresight, +x right, +y down)
    f_px = instrument.focal_length / instrument.pixel_pitch
    d = float(np.linalg.norm(pos)) if length is None else length
    hw, hh = instrument.width / 2 / f_px, instrument.height / 2 / f_px
    corners = np.array([[-hw, -hh, 1.0], [hw, -hh, 1.0], [hw, hh, 1.0], [-hw, hh, 1.0]]) * d
    return np.vstack([pos, pos + corners @ R])


def frusta(arrays: dict, frames, instrument, length: float | None = None):
    """Wire frusta of several frames (lines apex-corner and around the far rectangle)."""
    import pyvista as pv

    points, lines = [], []
    for n, k in enumerate(frames):
        points.append(frustum_points(arrays, k, instrument, length))
        b = 5 * n
        for c in range(4):
            lines += [2, b, b + 1 + c, 2, b + 1 + c, b + 1 + (c + 1) % 4]
    if not points:
        return pv.PolyData()
    return pv.PolyData(np.vstack(points), lines=np.asarray(lines, dtype=np.int64))


def sampled_frames(count: int, shown: int = 12) -> list[int]:
    """Up to ``shown`` evenly spaced frame indices of ``count`` frames."""
    return sorted({int(round(x)) for x in np.linspace(0, count - 1, min(count, shown))})


def sun_arrow(arrays: dict, k: int, length: float, start: float = 0.0):
    """Arrow towards the Sun (ICRF), from ``start`` metres off the body centre, ``length`` long."""
    import pyvista as pv

    direction = np.asarray(arrays["sun_dir"][k], dtype=np.float64)
    return pv.Arrow(start=tuple(direction * start), direction=direction, scale=float(length), tip_length=0.12,
                    shaft_radius=0.006, tip_radius=0.02)


def body_axes(arrays: dict, k: int, length: float) -> list[tuple[object, str]]:
    """The body's x (red), y (green) and z = spin pole (blue) axes at frame ``k`` as (line, colour)."""
    import pyvista as pv

    R_body_to_icrf = np.asarray(arrays["R_body_from_icrf"][k]).T
    return [(pv.Line((0.0, 0.0, 0.0), tuple(R_body_to_icrf[:, i] * length)), colour)
            for i, colour in enumerate(("red", "green", "blue"))]


def camera_axes(arrays: dict, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position (ICRF, body-centred) [m], boresight and image-up unit vectors of frame ``k``'s camera.

    The camera frame is +z boresight, +x right, +y down (``R_cam_from_icrf``, pointing errors included),
    so the view-up of a 3D camera that sees what the frame sees is -y.
    """
    R = np.asarray(arrays["R_cam_from_icrf"][k], dtype=np.float64)
    return np.asarray(arrays["rel_r_m"][k], dtype=np.float64), R[2].copy(), -R[1].copy()


def camera_view(camera, arrays: dict, k: int, instrument, aspect: float) -> None:
    """Set a VTK/pyvista ``camera`` to frame ``k``'s pose and the instrument's field of view.

    ``aspect`` is the window's width / height. The whole sensor is kept in view: VTK's view angle is
    vertical, so a window narrower than the sensor gets the horizontal angle instead; with the sensor's
    aspect the window shows exactly the frame (pinhole, principal point at the centre).
    """
    pos, forward, up = camera_axes(arrays, k)
    f_px = instrument.focal_length / instrument.pixel_pitch
    distance = float(np.linalg.norm(pos))
    camera.position = tuple(pos)
    camera.focal_point = tuple(pos + forward * distance)
    camera.up = tuple(up)
    horizontal = aspect < instrument.width / instrument.height
    half = (instrument.width if horizontal else instrument.height) / 2.0 / f_px
    camera.SetUseHorizontalViewAngle(bool(horizontal))
    camera.view_angle = float(np.degrees(2.0 * np.arctan(half)))
    camera.clipping_range = (max(distance * 1e-3, 1e-3), distance * 10.0)


def image_plane(arrays: dict, k: int, instrument, distance: float):
    """The sensor's image as a textured rectangle ``distance`` in front of frame ``k``'s camera (ICRF).

    The rectangle is the frustum's cross-section there, so a texture of the rendered frame registers
    with the 3D scene seen from the camera. Texture coordinates put image row 0 (the top, -y) at v = 1.
    """
    import pyvista as pv

    corners = frustum_points(arrays, k, instrument, distance)[1:]  # image corners (0,0), (w,0), (w,h), (0,h)
    pos = np.asarray(arrays["rel_r_m"][k], dtype=np.float64)
    corners = pos + (corners - pos) * (distance / np.linalg.norm(pos))  # frustum_points scales by |pos|
    plane = pv.PolyData(corners, faces=np.array([4, 0, 1, 2, 3]))
    plane.active_texture_coordinates = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]])
    return plane


def frame_texture(image: np.ndarray):
    """A display image (2D grey or RGB, any dtype) as a pyvista texture (row 0 = top)."""
    import pyvista as pv

    x = np.asarray(image, dtype=np.float64)
    lo, hi = float(np.min(x)), float(np.max(x))
    grey = np.clip((x - lo) / (hi - lo if hi > lo else 1.0), 0.0, 1.0)
    rgb = (255 * grey).astype(np.uint8)
    if rgb.ndim == 2:
        rgb = np.repeat(rgb[..., None], 3, axis=2)
    return pv.Texture(np.ascontiguousarray(rgb))  # pyvista flips rows: row 0 ends at v = 1 (top)


def silhouette(rgb: np.ndarray, background, tolerance: int = 12) -> np.ndarray:
    """Pixels of a screenshot that differ from the background colour (bool mask)."""
    bg = np.asarray(background, dtype=np.int64)[:3]
    return np.abs(np.asarray(rgb[..., :3], dtype=np.int64) - bg).max(axis=-1) > tolerance


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two masks (1.0 when both are empty)."""
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)
