"""The Reconstruction result tab: which model it shows, a switcher among the candidates, the error-coloured
mesh or completeness, the sparse points with the reconstructed cameras beside the true ones, scores,
camera errors (exact poses labelled as such) and the matches per frame and per pair.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtGui import QColor, QPainter, QPen, QPixmap
from PySide6.QtWidgets import (QComboBox, QHBoxLayout, QLabel, QSizePolicy, QSplitter, QTableWidget, QTabWidget,
                               QVBoxLayout, QWidget)

from . import results
from .image_view import to_qimage
from .plots import fill_table
from .tab_analysis import load_ply, score_rows, stage_note

VIEWS = ("error of the reconstruction", "completeness of the truth", "sparse points and cameras")
EXACT = "exact poses (not estimated)"


class ReconstructionTab(QWidget):
    """Reconstructed models against the truth: 3D view, scores, camera errors and matches."""

    title = "Reconstruction"

    def __init__(self, parent=None):
        super().__init__(parent)
        self.note = QLabel("")
        self.note.setWordWrap(True)
        self.shown = QLabel("")  # which model, its score, mapper kind, dense method
        self.shown.setWordWrap(True)
        self.shown.setTextFormat(Qt.RichText)
        self.model_choice = QComboBox()
        self.model_choice.setToolTip("the reconstructed candidates: the chosen one first")
        self.model_choice.setSizeAdjustPolicy(QComboBox.AdjustToContents)
        self.view_choice = QComboBox()
        self.view_choice.addItems(VIEWS)
        self.fit_choice = QComboBox()
        self.fit_choice.addItems(["fit: body and cameras", "fit: body"])
        self.fit_choice.setToolTip("the sparse view: the whole arc of cameras, or the body's points close up "
                                   "(seen from the mean camera direction)")
        self.metrics = QTableWidget()
        self.metrics.setSortingEnabled(True)
        self.camera_note = QLabel("")
        self.camera_note.setWordWrap(True)
        self.cameras = QTableWidget()
        self.cameras.setSortingEnabled(True)
        self.matches = QTableWidget()
        self.matches.setSortingEnabled(True)
        self.pair_a, self.pair_b = QComboBox(), QComboBox()
        self.pair_note = QLabel("")
        self.pair_note.setWordWrap(True)
        self.pair_view = QLabel("")
        self.pair_view.setAlignment(Qt.AlignCenter)
        self.pair_view.setMinimumSize(300, 140)
        self.pair_view.setSizePolicy(QSizePolicy.Ignored, QSizePolicy.Ignored)
        self.pair_view.setStyleSheet("background: black; color: #aaa;")
        self._host = QWidget()
        self._host_layout = QVBoxLayout(self._host)
        self._host_layout.setContentsMargins(0, 0, 0, 0)
        self.plotter = None  # made on first result (a second VTK window costs start-up time)

        cams = QWidget()
        cl = QVBoxLayout(cams)
        cl.setContentsMargins(0, 0, 0, 0)
        cl.addWidget(self.camera_note)
        cl.addWidget(self.cameras, 1)
        match_page = QWidget()
        ml = QVBoxLayout(match_page)
        ml.setContentsMargins(0, 0, 0, 0)
        pair_row = QHBoxLayout()
        pair_row.addWidget(QLabel("pair"))
        pair_row.addWidget(self.pair_a)
        pair_row.addWidget(self.pair_b)
        pair_row.addStretch(1)
        match_split = QSplitter(Qt.Vertical)
        match_split.addWidget(self.matches)
        pair_box = QWidget()
        pl = QVBoxLayout(pair_box)
        pl.setContentsMargins(0, 0, 0, 0)
        pl.addLayout(pair_row)
        pl.addWidget(self.pair_note)
        pl.addWidget(self.pair_view, 1)
        match_split.addWidget(pair_box)
        ml.addWidget(match_split)
        self.side = QTabWidget()
        self.side.addTab(self.metrics, "Scores")
        self.side.addTab(cams, "Cameras")
        self.side.addTab(match_page, "Matches")
        split = QSplitter(Qt.Horizontal)
        split.addWidget(self._host)
        split.addWidget(self.side)
        split.setSizes([600, 450])
        top = QHBoxLayout()
        top.addWidget(QLabel("model"))
        top.addWidget(self.model_choice)
        top.addWidget(self.view_choice)
        top.addWidget(self.fit_choice)
        top.addWidget(self.note, 1)
        layout = QVBoxLayout(self)
        layout.addLayout(top)
        layout.addWidget(self.shown)
        layout.addWidget(split, 1)
        self.view_choice.currentIndexChanged.connect(lambda _: self._draw())
        self.fit_choice.currentIndexChanged.connect(lambda _: self._draw())
        self.model_choice.currentIndexChanged.connect(lambda _: self._model_changed())
        self.pair_a.currentIndexChanged.connect(lambda _: self._draw_pair())
        self.pair_b.currentIndexChanged.connect(lambda _: self._draw_pair())
        self._ctx = None
        self._models: list[dict] = []
        self._key = None
        self.filled = False
        self.shown_scalar = None
        self.shown_model = None
        self.shown_pair: tuple[np.ndarray, np.ndarray] | None = None
        self.drawn_counts: dict[str, int] = {}

    # --- state --------------------------------------------------------------------------------
    def _entries(self):
        ctx = self._ctx
        if ctx is None or not ctx.states:
            return None, None
        rec, ev = ctx.states.get("reconstruct"), ctx.states.get("evaluate")
        return (rec.entry if rec is not None else None), (ev.entry if ev is not None else None)

    def _cfg(self):
        return self._ctx.project.model.reconstruction

    def update_results(self, ctx) -> None:
        """Show the evaluate/reconstruct results of the current parameters, or say why there are none."""
        self._ctx = ctx
        notes = [n for n in (stage_note(ctx, "reconstruct"), stage_note(ctx, "evaluate")) if n]
        rec, ev = self._entries()
        rows = []
        if ev is not None:
            r = ev.result or {}
            rows += score_rows(r)
            rows += [[k, v] for k, v in (r.get("metrics") or {}).items()]
            rows += [[k, r[k]] for k in ("radius_m", "tau_m") if k in r]
            cams = r.get("cameras") or {}
            rows += [[f"cameras.{k}", v] for k, v in cams.items() if isinstance(v, (int, float))]
        if rec is not None:
            r = rec.result or {}
            rows += [[f"reconstruct.{k}", v] for k, v in r.items() if isinstance(v, (int, float, str))]
            rows += [["diagnosis", d] for d in r.get("diagnoses", [])]
            rows += [[f"time.{k} [s]", v] for k, v in (r.get("timings_s") or {}).items()]
        fill_table(self.metrics, ["quantity", "value"], rows)
        self.note.setText("; ".join(notes) if notes else "")
        key = (rec.key if rec is not None and hasattr(rec, "key") else id(rec), id(ev))
        if key != self._key:  # other results: list their models again, the chosen one selected
            self._key = key
            self._models = results.reconstruction_models(rec.result or {}, ev.result if ev else None, self._cfg()) \
                if rec is not None and (rec.result or {}).get("enabled", True) else []
            self.model_choice.blockSignals(True)
            self.model_choice.clear()
            self.model_choice.addItems([m["label"] for m in self._models])
            self.model_choice.blockSignals(False)
            self._model_changed(redraw=False)
        self.filled = bool(rows)
        self._draw()

    @property
    def model(self) -> dict | None:
        """The model the tab shows (an entry of :func:`app.results.reconstruction_models`)."""
        i = self.model_choice.currentIndex()
        return self._models[i] if 0 <= i < len(self._models) else None

    def _model_changed(self, redraw: bool = True) -> None:
        model = self.model
        rec, ev = self._entries()
        item_model = self.view_choice.model()
        for i in (0, 1):  # the error / completeness files are of the chosen model's surface
            item_model.item(i).setEnabled(model is None or model["chosen"])
        if model is not None and not model["chosen"] and self.view_choice.currentIndex() < 2:
            self.view_choice.blockSignals(True)
            self.view_choice.setCurrentIndex(2)
            self.view_choice.blockSignals(False)
        if model is None or rec is None:
            self.shown.setText("")
            fill_table(self.cameras, [], [])
            fill_table(self.matches, [], [])
            self.camera_note.setText("")
            self.shown_model = None
        else:
            self.shown_model = model["name"]
            self.shown.setText(results.model_caption(model, rec.result, ev.result if ev else None, self._cfg()))
            self._fill_cameras(model, rec, ev)
            self._fill_matches(model, rec)
        if redraw:
            self._draw()

    def _fill_cameras(self, model, rec, ev) -> None:
        placed = results.placed_model(rec, ev.result if ev else None, model)
        if placed is None:
            fill_table(self.cameras, [], [])
            self.camera_note.setText("not evaluated: no camera errors")
            return
        kind = EXACT if model["exact"] else {"navigation": "navigation knowledge refined by bundle adjustment",
                                             "reference": "perturbed simulated poses"}.get(model["kind"], "estimated by SfM")
        suffix = f" — {EXACT}" if model["exact"] else ""
        headers = ["frame", f"position error [m]{suffix}", f"rotation error [deg]{suffix}"]
        per = placed["per_frame"]
        fill_table(self.cameras, headers, [[n, p.get("position_m"), p.get("rotation_deg")]
                                           for n, p in zip(placed["names"], per)])
        text = f"<b>{model['name']}</b>: {kind}. Errors after the mission placement ({placed['placement']})."
        if model["exact"]:
            text += (f" <b>{EXACT}</b>: these cameras are the simulated ones, so the errors measure the placement "
                     "only and say nothing about how well SfM would estimate them.")
        self.camera_note.setText(text)

    def _fill_matches(self, model, rec) -> None:
        rows = results.frame_matches(rec, rec.result, model)
        fill_table(self.matches, ["frame", "SIFT keypoints", "registered", "observations (inliers in 3D points)"],
                   [[r["frame"], r["keypoints"], "yes" if r["registered"] else "no", r["observations"]] for r in rows])
        names = [r["frame"] for r in rows if r["registered"]]
        for combo, index in ((self.pair_a, 0), (self.pair_b, 1)):
            combo.blockSignals(True)
            combo.clear()
            combo.addItems(names)
            mid = len(names) // 2
            combo.setCurrentIndex(min(mid + index, len(names) - 1) if names else -1)
            combo.blockSignals(False)
        self._draw_pair()

    # --- drawing ------------------------------------------------------------------------------
    def _draw_pair(self) -> None:
        """The two frames side by side with a line per shared 3D point."""
        model, (rec, _) = self.model, self._entries()
        a, b = self.pair_a.currentText(), self.pair_b.currentText()
        self.shown_pair = None
        if model is None or rec is None or not a or not b:
            self.pair_view.setText("no registered frames")
            return
        from pipeline.stages.reconstruct import IMAGES

        images = [results.read_png(rec.file(IMAGES) / f"{n}.png") for n in (a, b)]
        if any(im is None for im in images):
            self.pair_view.setText("the frames as given to SIFT are not in the results")
            return
        xa, xb = results.pair_matches(rec, model, a, b)
        self.shown_pair = (xa, xb)
        self.pair_note.setText(f"{len(xa)} matches between {a} and {b}: the 3D points both observe in "
                               f"{model['name']} (verified and triangulated; the COLMAP database with the raw "
                               "matches is not kept)")
        h = max(im.shape[0] for im in images)
        w0 = images[0].shape[1]
        canvas = np.zeros((h, w0 + images[1].shape[1]), dtype=np.float64)
        for im, x0 in zip(images, (0, w0)):
            grey = im.astype(np.float64) if im.ndim == 2 else im[..., :3].mean(axis=2)
            canvas[:im.shape[0], x0:x0 + im.shape[1]] = grey / max(float(grey.max()), 1.0)
        pixmap = QPixmap.fromImage(to_qimage(canvas))
        painter = QPainter(pixmap)
        painter.setRenderHint(QPainter.Antialiasing)
        for n, (p, q) in enumerate(zip(xa, xb)):
            painter.setPen(QPen(QColor.fromHsv((37 * n) % 360, 220, 255), 1))
            painter.drawLine(int(p[0]), int(p[1]), int(q[0] + w0), int(q[1]))
        painter.end()
        self.pair_view.setPixmap(pixmap.scaled(max(self.pair_view.width(), 300), max(self.pair_view.height(), 140),
                                               Qt.KeepAspectRatio, Qt.SmoothTransformation))

    def _draw(self) -> None:
        rec, ev = self._entries()
        if ev is None or rec is None:
            if self.plotter is not None:
                self.plotter.clear()
            return
        if self.plotter is None:
            from pyvistaqt import QtInteractor

            self.plotter = QtInteractor(self._host, multi_samples=0)
            self.plotter.disable_anti_aliasing()
            self._host_layout.addWidget(self.plotter.interactor)
        p = self.plotter
        p.clear()
        self.drawn_counts = {}
        which = self.view_choice.currentIndex()
        self.fit_choice.setEnabled(which == 2)
        if which == 2:
            body = self._draw_sparse(p, rec, ev)
        else:
            self._draw_surface(p, ev, which)
            body = None
        if body is not None and self.fit_choice.currentIndex() == 1:
            centre, radius, direction = body
            p.reset_camera(bounds=tuple(np.ravel([[c - 1.5 * radius, c + 1.5 * radius] for c in centre])))
            p.camera.focal_point = tuple(centre)
            p.camera.position = tuple(centre + direction * 8 * radius)
        else:
            p.reset_camera()
        p.render()

    def _draw_surface(self, p, ev, which: int) -> None:
        from pipeline.stages.evaluate import RECON_ERROR, TRUTH_COMPLETENESS

        name, scalars = ((RECON_ERROR, ("error_m",)) if which == 0 else (TRUTH_COMPLETENESS, ("distance_m", "covered")))
        loaded = load_ply(ev.file(name), scalars)
        self.shown_scalar = None if loaded is None else loaded[1]
        if loaded is None:
            p.add_text(f"{name} missing", font_size=10)
            return
        mesh, scalar = loaded
        truth = load_ply(ev.file(TRUTH_COMPLETENESS), ()) if which == 0 else None
        if truth is not None:  # the truth as a faint overlay behind the reconstruction
            p.add_mesh(truth[0], color="#dddddd", opacity=0.15)
        kwargs = {"scalars": scalar, "cmap": "coolwarm" if scalar == "error_m" else "viridis",
                  "scalar_bar_args": {"title": f"{scalar} [m]" if scalar != "covered" else "covered"}} if scalar else {}
        if scalar == "error_m":
            limit = float(np.nanpercentile(np.abs(mesh.point_data[scalar]), 98)) or 1.0
            kwargs["clim"] = (-limit, limit)
        p.add_mesh(mesh, **kwargs) if mesh.n_cells else p.add_points(mesh, **kwargs)

    def _draw_sparse(self, p, rec, ev):
        """The model's points and cameras placed in the body frame, the true cameras and the truth.

        Returns (centre, radius, unit direction towards the cameras) of the body for the close-up fit, or None.
        """
        import pyvista as pv

        from pipeline.stages.evaluate import TRUTH_COMPLETENESS

        self.shown_scalar = None
        model = self.model
        placed = results.placed_model(rec, ev.result, model) if model is not None else None
        if placed is None:
            p.add_text("this model was not evaluated", font_size=10)
            return None
        truth = load_ply(ev.file(TRUTH_COMPLETENESS), ())
        if truth is not None:
            p.add_mesh(truth[0], color="#dddddd", opacity=0.25)
        p.add_points(placed["points"], color="#ffb300", point_size=4, render_points_as_spheres=False,
                     label=f"{len(placed['points'])} points of {model['name']}")
        scene = self._ctx.states.get("scene")
        true_centres = None
        if scene is not None and scene.entry is not None:
            from pipeline.stages.scene import frame_arrays

            true_centres = np.asarray(frame_arrays(scene.entry)["cam_pos_body_m"])[placed["frames"]]
        p.add_points(placed["centres"], color="#e53935", point_size=9, render_points_as_spheres=False,
                     label="reconstructed cameras" + (f" ({EXACT})" if model["exact"] else ""))
        self.drawn_counts = {"points": len(placed["points"]), "cameras": len(placed["centres"])}
        if true_centres is not None:
            p.add_points(true_centres, color="#43a047", point_size=9, render_points_as_spheres=False,
                         label="true cameras")
            segments = np.empty((2 * len(true_centres), 3))
            segments[0::2], segments[1::2] = placed["centres"], true_centres
            p.add_mesh(pv.line_segments_from_points(segments), color="#9e9e9e", line_width=1)
            self.drawn_counts["true_cameras"] = len(true_centres)
        p.add_legend(bcolor=(0.1, 0.1, 0.1), face="rectangle", size=(0.34, 0.12), loc="upper left")
        pts = placed["points"] if truth is None else np.asarray(truth[0].points)
        centre = np.median(pts, axis=0) if truth is None else pts.mean(axis=0)
        radius = float(np.percentile(np.linalg.norm(pts - centre, axis=1), 95)) or 1.0
        direction = placed["centres"].mean(axis=0) - centre
        return centre, radius, direction / max(float(np.linalg.norm(direction)), 1e-30)
