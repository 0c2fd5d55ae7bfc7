"""The 3D fly-by view: truth shape, trajectory, camera frusta, Sun direction and body axes (pyvistaqt).

MSAA is off (4x multisampling costs 2.5-3x per frame on llvmpipe). :meth:`SceneView.show_frame`
only moves what changes with the frame (body orientation, current frustum, axes, marker), so
scrubbing the timeline stays interactive.

The body is tiny against the trajectory (a 780 m body seen along a 40 km arc is a few pixels in the
whole-fly-by view), so that view marks it with a labelled marker that stays visible at any zoom, and an
inset in the lower right corner shows the body itself, magnified, from the current camera's side (the
close-up a user looks for next; Cosmographia and GMAT mark small bodies the same way). *Camera view*
looks through the frame's camera (pose with pointing errors, the instrument's field of view) with the
rendered frame laid over the scene on the frustum's cross-section (opacity slider), so the two can be
compared directly (``tests/test_camera_view.py`` checks the registration against Cycles frames).
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QHBoxLayout, QLabel, QPushButton, QSlider, QVBoxLayout, QWidget

from . import scene3d, scene3d_bodies

BACKGROUND = "#10141c"
INSET = (0.68, 0.0, 1.0, 0.36)  # viewport of the body inset (x0, y0, x1, y1), lower right


class SceneView(QWidget):
    """pyvista ``QtInteractor`` with the fly-by scene of one project.

    Attributes
    ----------
    frame_source : callable or None
        ``frame_source(k) -> (image, label) or None``: the frame laid over the camera view (the main
        window gives the Cycles render when the render stage has run, else the quick-look preview).
    """

    def __init__(self, parent=None, max_faces: int = 40_000):
        super().__init__(parent)
        from pyvistaqt import QtInteractor

        self.max_faces = max_faces
        self.plotter = QtInteractor(self, multi_samples=0, line_smoothing=False, point_smoothing=False)
        self.plotter.disable_anti_aliasing()
        self.plotter.set_background(BACKGROUND)
        self.caption = QLabel("no scene yet")
        self.caption.setWordWrap(True)
        self.fit_all = QPushButton("Whole fly-by")
        self.fit_body = QPushButton("Body")
        self.camera_button = QPushButton("Camera view")
        self.camera_button.setCheckable(True)
        self.camera_button.setToolTip("look through the frame's camera (its pose and field of view) with the "
                                      "rendered frame overlaid")
        self.opacity = QSlider(Qt.Horizontal)
        self.opacity.setRange(0, 100)
        self.opacity.setValue(50)
        self.opacity.setMaximumWidth(120)
        self.opacity.setToolTip("opacity of the rendered frame over the camera view")
        self.opacity_label = QLabel("overlay 50 %")
        self.fit_all.clicked.connect(self.view_all)
        self.fit_body.clicked.connect(self.view_body)
        self.camera_button.toggled.connect(self.set_camera_mode)
        self.opacity.valueChanged.connect(self._set_opacity)
        row = QHBoxLayout()
        row.addWidget(self.fit_all)
        row.addWidget(self.fit_body)
        row.addWidget(self.camera_button)
        row.addWidget(self.opacity)
        row.addWidget(self.opacity_label)
        row.addWidget(self.caption, 1)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.plotter.interactor, 1)
        layout.addLayout(row)
        self._arrays = None
        self._instrument = None
        self._actors: dict[str, object] = {}
        self._inset = None
        self.frame_source: Callable[[int], tuple[np.ndarray, str] | None] | None = None
        self.camera_mode = False
        self.overlay_label = ""  # what the overlay shows ('' when none)
        self.shown_frame = -1
        self._set_opacity(self.opacity.value())

    # --- scene --------------------------------------------------------------------------------
    def set_scene(self, arrays: dict, vertices: np.ndarray, faces: np.ndarray, instrument) -> None:
        """Draw a computed scene (scene-stage arrays, truth mesh in body axes, instrument model)."""
        p = self.plotter
        p.clear()
        self._actors.clear()
        self._arrays, self._instrument = arrays, instrument
        from pipeline.render.quicklook import decimate

        vertices, faces = decimate(vertices, faces, self.max_faces)  # facets below a pixel are invisible anyway
        radius = float(np.linalg.norm(vertices, axis=1).max())
        self._radius = radius
        self._actors["body"] = p.add_mesh(scene3d.truth_mesh(vertices, faces), color="#b9aa94", smooth_shading=False,
                                          ambient=0.12, name="body", render=False)
        for j, (v, f) in enumerate(scene3d_bodies.secondaries(arrays)):  # a multiple system's other bodies
            self._actors[f"secondary{j}"] = p.add_mesh(scene3d.truth_mesh(*decimate(v, f, self.max_faces)),
                                                       color=scene3d_bodies.COLOUR, smooth_shading=False,
                                                       ambient=0.12, name=f"secondary{j}", render=False)
        import pyvista as pv

        p.remove_all_lights()  # lit by the Sun only: the terminator shows the illumination of the frame
        self._sun_light = pv.Light(focal_point=(0.0, 0.0, 0.0), light_type="scene light")
        p.add_light(self._sun_light)
        self._actors["trajectory"] = p.add_mesh(scene3d.trajectory(arrays), color="#4fc3f7", line_width=2,
                                                name="trajectory", lighting=False, render=False)
        count = int(arrays["t_s"].size)
        sampled = scene3d.sampled_frames(count)
        short = 0.3 * float(np.linalg.norm(arrays["rel_r_m"], axis=1).min())
        self._actors["frusta"] = p.add_mesh(scene3d.frusta(arrays, sampled, instrument, length=short),
                                            color="#78909c", line_width=1, name="frusta", lighting=False, render=False)
        reach = float(np.linalg.norm(arrays["rel_r_m"], axis=1).min())
        self._sun_length = max(3 * radius, 0.3 * reach)
        # the body is a few pixels in the whole-fly-by view: a marker that is never hidden or too small
        across = float(np.ptp(vertices, axis=0).max())
        p.add_points(np.zeros((1, 3)), color="#ff7043", point_size=16, render_points_as_spheres=False,
                     name="body-marker", reset_camera=False, render=False)
        p.add_point_labels(np.zeros((1, 3)), [f"      body, {across:.0f} m across"], show_points=False,
                           text_color="#ffccbc", font_size=14, shape=None, always_visible=True, name="marker",
                           reset_camera=False, render=False)  # the spaces keep the text right of the marker
        self._make_inset(pv)
        p.add_axes()
        self.show_frame(int(np.argmin(arrays["distance_m"])))
        self.view_all()

    def _make_inset(self, pv) -> None:
        """The body close-up in the lower right corner: the body mesh in a second renderer."""
        from pyvista.plotting.renderer import Renderer

        if self._inset is None:
            self._inset = Renderer(self.plotter, border=True, border_color="#ff7043", border_width=2.0)
            self._inset.SetViewport(*INSET)
            self._inset.set_background("#1b2230")
            self.plotter.ren_win.AddRenderer(self._inset)
        inset = self._inset
        inset.RemoveAllViewProps()
        inset.remove_all_lights()
        # its own copy, shaded here (Lambert from the frame's Sun, per face) and drawn unlit: VTK lights in a
        # second renderer were shaded as if seen by the main view's camera (VTK 9, llvmpipe)
        body = self._actors["body"].mapper.dataset
        twin = body.copy()
        tri = twin.points[np.asarray(twin.faces).reshape(-1, 4)[:, 1:]]  # (n, 3 corners, 3)
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normals *= np.sign(np.einsum("ij,ij->i", normals, tri.mean(axis=1)))[:, None]  # outwards
        self._inset_normals = normals / np.maximum(np.linalg.norm(normals, axis=1), 1e-30)[:, None]
        twin.cell_data["rgb"] = np.zeros((twin.n_cells, 3), dtype=np.uint8)
        self._inset_mesh = twin
        actor = pv.Actor(mapper=pv.DataSetMapper(twin))
        mapper = actor.mapper  # the face colours as they are (no colour map)
        mapper.SetScalarModeToUseCellFieldData()
        mapper.SelectColorArray("rgb")
        mapper.SetColorModeToDirectScalars()
        mapper.ScalarVisibilityOn()
        actor.prop.lighting = False
        self._actors["inset_body"] = actor
        inset.add_actor(actor)
        text = pv.Text("body, magnified", position=(6, 6))
        text.prop.font_size = 12
        text.prop.color = "#ffccbc"
        inset.add_actor(text)

    def _place_inset(self, k: int) -> None:
        if self._inset is None:
            return
        direction = np.asarray(self._arrays["rel_r_m"][k], dtype=np.float64)
        cam = self._inset.camera
        cam.focal_point = (0.0, 0.0, 0.0)
        cam.position = tuple(direction / np.linalg.norm(direction) * 8 * self._radius)
        cam.up = tuple(scene3d.camera_axes(self._arrays, k)[2])
        cam.view_angle = 20.0  # the body (2 R at 8 R) fills about 70 % of the inset's height, seen from the camera
        cam.clipping_range = (self._radius, 16 * self._radius)
        sun_body = np.asarray(self._arrays["R_body_from_icrf"][k]) @ np.asarray(self._arrays["sun_dir"][k], float)
        lambert = np.clip(self._inset_normals @ sun_body, 0.0, 1.0)
        shade = 0.12 + 0.88 * lambert  # the main view's ambient term, so both views read alike
        self._inset_mesh.cell_data["rgb"][:] = (np.array([0xB9, 0xAA, 0x94]) * shade[:, None]).astype(np.uint8)
        self._inset_mesh.Modified()

    # --- camera presets -----------------------------------------------------------------------
    def view_all(self) -> None:
        """Fit the whole trajectory in the view (the body marked, and shown in the inset)."""
        if self._arrays is None:
            return
        self._leave_camera_mode()
        self._set_marker(True)
        self.plotter.view_vector((0.3, -1.0, 0.6))
        self.plotter.reset_camera()
        self.plotter.render()

    def view_body(self) -> None:
        """Look at the body from the current camera's side, the body filling about a third of the view."""
        if self._arrays is None:
            return
        self._leave_camera_mode()
        self._set_marker(False)  # the body fills the view: the marker would cover its centre
        k = max(self.shown_frame, 0)
        r = self._radius
        self.plotter.reset_camera(bounds=(-3 * r, 3 * r, -3 * r, 3 * r, -3 * r, 3 * r))
        direction = np.asarray(self._arrays["rel_r_m"][k], dtype=np.float64)
        self.plotter.camera.focal_point = (0.0, 0.0, 0.0)
        self.plotter.camera.position = tuple(direction / np.linalg.norm(direction) * 12 * r)
        self.plotter.render()

    def set_camera_mode(self, on: bool) -> None:
        """Look through the current frame's camera (on) or go back to the whole fly-by (off)."""
        if self.camera_button.isChecked() != on:
            self.camera_button.setChecked(on)  # comes back here through the toggled signal
            return
        self.camera_mode = bool(on) and self._arrays is not None
        for name in ("trajectory", "frusta", "current", "camera", "sun"):
            actor = self._actors.get(name)
            if actor is not None:
                actor.visibility = not self.camera_mode
        self._set_marker(not self.camera_mode)
        if self._inset is not None:
            self._inset.SetDraw(not self.camera_mode)
        if self._arrays is None:
            return
        if self.camera_mode:
            self.show_frame(max(self.shown_frame, 0))
        else:
            self._remove_overlay()
            self.view_all()

    def _leave_camera_mode(self) -> None:
        if self.camera_mode:
            self.camera_button.blockSignals(True)
            self.camera_button.setChecked(False)
            self.camera_button.blockSignals(False)
            self.camera_mode = False
            for name in ("trajectory", "frusta", "current", "camera", "sun"):
                if self._actors.get(name) is not None:
                    self._actors[name].visibility = True
            if self._inset is not None:
                self._inset.SetDraw(True)
            self._remove_overlay()

    def _set_marker(self, on: bool) -> None:
        for name in ("body-marker", "marker-labels"):  # the point, and add_point_labels' text
            actor = self.plotter.actors.get(name)
            if actor is not None:
                actor.SetVisibility(on)

    def _set_opacity(self, value: int) -> None:
        self.opacity_label.setText(f"overlay {value} %")
        actor = self._actors.get("overlay")
        if actor is not None:
            actor.prop.opacity = value / 100.0
            self.plotter.render()

    def _remove_overlay(self) -> None:
        if self._actors.pop("overlay", None) is not None:
            self.plotter.remove_actor("overlay", render=False)
        self.overlay_label = ""

    def _show_overlay(self, k: int) -> None:
        """The frame from :attr:`frame_source` on the frustum's cross-section half-way to the body."""
        self._remove_overlay()
        shown = self.frame_source(k) if self.frame_source is not None else None
        if shown is None:
            return
        image, label = shown
        distance = 0.5 * float(np.linalg.norm(self._arrays["rel_r_m"][k]))
        self._actors["overlay"] = self.plotter.add_mesh(
            scene3d.image_plane(self._arrays, k, self._instrument, distance), texture=scene3d.frame_texture(image),
            lighting=False, opacity=self.opacity.value() / 100.0, name="overlay", reset_camera=False, render=False)
        self.overlay_label = label

    def refresh_overlay(self, k: int) -> None:
        """Take a frame that arrived later (the preview renders in its own thread) into the camera view."""
        if self.camera_mode and k == self.shown_frame and not self.overlay_label.startswith("rendered"):
            self.show_frame(k)

    # --- frames -------------------------------------------------------------------------------
    def show_frame(self, k: int) -> None:
        """Rotate the body to frame ``k`` and draw its frustum, camera, Sun direction and axes."""
        if self._arrays is None:
            return
        a, p = self._arrays, self.plotter
        self._actors["body"].user_matrix = scene3d.body_matrix(a, k)
        if "inset_body" in self._actors:
            self._actors["inset_body"].user_matrix = self._actors["body"].user_matrix
        for j in range(len(scene3d_bodies.secondaries(a))):
            self._actors[f"secondary{j}"].user_matrix = scene3d_bodies.secondary_matrix(a, k, j)
        self._actors["current"] = p.add_mesh(scene3d.frusta(a, [k], self._instrument), color="#ffca28", line_width=3,
                                             name="current", lighting=False, reset_camera=False, render=False)
        self._actors["sun"] = p.add_mesh(scene3d.sun_arrow(a, k, self._sun_length, start=1.3 * self._radius),
                                         color="#fff176", name="sun", lighting=False, reset_camera=False, render=False)
        self._sun_light.position = tuple(np.asarray(a["sun_dir"][k], dtype=np.float64) * 1e3 * self._sun_length)
        for i, (line, colour) in enumerate(scene3d.body_axes(a, k, 1.8 * self._radius)):
            p.add_mesh(line, color=colour, line_width=3, name=f"axis{i}", lighting=False,
                       reset_camera=False, render=False)
        self._actors["camera"] = p.add_points(np.asarray(a["rel_r_m"][k:k + 1], dtype=np.float64), color="#ffca28",
                                              point_size=10, render_points_as_spheres=False, name="camera",
                                              reset_camera=False, render=False)
        self._place_inset(k)
        self.shown_frame = k
        if self.camera_mode:
            for name in ("current", "camera", "sun"):
                self._actors[name].visibility = False
            size = self.plotter.interactor.size()
            scene3d.camera_view(p.camera, a, k, self._instrument, size.width() / max(size.height(), 1))
            self._show_overlay(k)
            inst = self._instrument
            over = (f"overlay: {self.overlay_label} (slider: opacity)" if self.overlay_label
                    else "no rendered frame to overlay yet")
            self.caption.setText(f"frame {k} through the camera: f = {1e3 * inst.focal_length:g} mm, "
                                 f"{inst.width}×{inst.height} px, pose with pointing errors; {over}; "
                                 "red/green/blue: body x/y/z (pole)")
        else:
            self.caption.setText(f"frame {k}: ICRF axes centred on the body (orange marker; inset: the body "
                                 "magnified); yellow: camera and frustum, light yellow arrow: Sun, "
                                 "red/green/blue: body x/y/z (pole), cyan: trajectory")
        p.render()

    def screenshot(self) -> np.ndarray:
        """The rendered view as an RGB array."""
        return self.plotter.screenshot(return_img=True)

    def close_view(self) -> None:
        """Release the VTK render window."""
        if self._inset is not None:
            self._inset.RemoveAllViewProps()
            self.plotter.ren_win.RemoveRenderer(self._inset)
            self._inset = None
        self.plotter.close()
