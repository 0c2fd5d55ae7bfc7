"""Frames and Compression result tabs."""

from __future__ import annotations

import numpy as np
from PySide6.QtWidgets import (QComboBox, QHBoxLayout, QLabel, QSplitter, QTableWidget, QVBoxLayout, QWidget)
from PySide6.QtCore import Qt

from . import results
from .image_view import ImageView
from .plots import PlotPane, fill_table


class FramesTab(QWidget):
    """Raw (rendered), composed and compressed frames with a stretch and the value under the cursor."""

    title = "Frames"

    def __init__(self, parent=None):
        super().__init__(parent)
        self.kind = QComboBox()
        self.kind.addItems(["raw", "composed", "compressed"])
        self.kind.setCurrentText("composed")
        self.stretch = QComboBox()
        self.stretch.addItems(list(results.STRETCHES))
        self.stretch.setCurrentText("asinh")
        self.view = ImageView()
        self.pixel = QLabel("move the mouse over the image for pixel values")
        top = QHBoxLayout()
        top.addWidget(QLabel("frame"))
        top.addWidget(self.kind)
        top.addWidget(QLabel("stretch"))
        top.addWidget(self.stretch)
        top.addWidget(self.pixel, 1)
        layout = QVBoxLayout(self)
        layout.addLayout(top)
        layout.addWidget(self.view, 1)
        self.kind.currentTextChanged.connect(lambda _: self.refresh())
        self.stretch.currentTextChanged.connect(lambda _: self.refresh())
        self.view.hovered.connect(self._hover)
        self._ctx = None
        self.unit = ""
        self.filled = False

    def update_results(self, ctx) -> None:
        """Show the current frame of the current results."""
        self._ctx = ctx
        self.refresh()

    def refresh(self) -> None:
        """Redraw with the chosen kind and stretch."""
        ctx = self._ctx
        if ctx is None or ctx.states is None:
            self.view.set_image(None, text="no project")
            self.filled = False
            return
        image, unit = results.frame_image(ctx.cache, ctx.states, self.kind.currentText(), ctx.frame,
                                          ctx.project.model.instrument)
        if image is None:
            self.view.set_image(None, text=unit)
            self.filled = False
            return
        self.unit = unit
        lo = 0.0 if unit != "ADU" else 0.0
        hi = float(image.max()) if unit != "ADU" else float(2 ** ctx.project.model.instrument.bit_depth - 1)
        self.view.set_image(image, results.stretch(image, self.stretch.currentText(), lo, hi))
        self.filled = True

    def _hover(self, x: int, y: int, value) -> None:
        shown = " ".join(f"{v:.6g}" for v in np.ravel(value)) if np.ndim(value) else f"{float(value):.6g}"
        self.pixel.setText(f"pixel ({x}, {y}) = {shown} {self.unit}")


class CompressionTab(QWidget):
    """Difference images (fixed and per-image scale), histogram without the zero bin, RD plot and table."""

    title = "Compression"

    def __init__(self, parent=None):
        super().__init__(parent)
        self.plot = PlotPane(size=(9.0, 5.0))
        self.table = QTableWidget()
        self.table.setSortingEnabled(True)
        self.summary = QLabel("")
        self.summary.setWordWrap(True)
        self.setting = QComboBox()
        self.setting.setToolTip("codec setting whose difference image is shown (the sent one, or a "
                                "rate-distortion setting applied to the composed frame)")
        self.setting.currentIndexChanged.connect(lambda _: self._redraw())
        self._settings: list = []
        self._fixed = ("", 1)
        self.shown_difference = None
        self._ctx = None
        split = QSplitter(Qt.Vertical)
        split.addWidget(self.plot)
        split.addWidget(self.table)
        split.setSizes([600, 250])
        top = QHBoxLayout()
        top.addWidget(self.summary, 1)
        top.addWidget(QLabel("difference of"))
        top.addWidget(self.setting)
        layout = QVBoxLayout(self)
        layout.addLayout(top)
        layout.addWidget(split, 1)
        self.filled = False
        self._entry_key = None

    def update_results(self, ctx) -> None:
        """Draw the current frame's differences and the stage's rate-distortion curves."""
        state = ctx.states.get("compress") if ctx.states else None
        if state is None or state.entry is None:
            self.summary.setText("Compression: not run yet for these parameters.")
            self.plot.fresh_figure()
            self.plot.draw()
            fill_table(self.table, [], [])
            self.filled, self._entry_key = False, None
            return
        self._ctx = ctx
        choices = results.settings(ctx.project.model)
        if choices != self._settings:
            self._settings = choices
            self.setting.blockSignals(True)
            self.setting.clear()
            self.setting.addItems([f"{c} @ {format(lv, 'g') if lv is not None else 'default'}" + (" (sent)" if i == 0 else "")
                                   for i, (c, lv) in enumerate(choices)])
            self.setting.blockSignals(False)
        r = state.entry.result
        psnr = "lossless" if r["psnr_db_mean"] is None else f"mean PSNR {r['psnr_db_mean']:.2f} dB"
        self.summary.setText(f"<b>{r['codec']} @ {r['level']}</b>: {r['frames']} frames, {r['bytes']:,} bytes "
                             f"(ratio {r['ratio']:.2f}, {r['bpp']:.3f} bit/px), {psnr}, SSIM {r['ssim_mean']:.4f}, "
                             f"max |error| {r['max_abs_error']} ADU")
        self._draw(ctx, state.entry)
        if self._entry_key != state.entry.key:  # the table does not depend on the frame
            rows = results.per_frame_metrics(ctx.cache, state.entry)
            headers = list(rows[0]) if rows else []
            fill_table(self.table, headers, [[row.get(h) for h in headers] for row in rows])
            self._entry_key = state.entry.key
        self.filled = True

    def _redraw(self) -> None:
        state = self._ctx.states.get("compress") if self._ctx and self._ctx.states else None
        if state is not None and state.entry is not None:
            self._draw(self._ctx, state.entry)

    def _draw(self, ctx, entry) -> None:
        fig = self.plot.fresh_figure()
        r = entry.result
        index = self.setting.currentIndex()
        diff = results.difference(ctx.cache, ctx.states, ctx.frame,
                                  None if index <= 0 else self._settings[index])
        axes = fig.subplots(2, 2)
        self.shown_difference = None if diff is None else diff[0]
        if diff is not None:
            d, label = diff
            absd = np.abs(d)
            if self._fixed[0] != entry.key:
                self._fixed = (entry.key, max(1, results.largest_error(ctx.cache, entry)))
            fixed = self._fixed[1]
            own = max(1, int(absd.max()))
            for ax, hi, title in ((axes[0, 0], fixed, f"|diff| fixed scale 0-{fixed} (all frames, all settings)"),
                                  (axes[0, 1], own, f"|diff| own scale 0-{own}")):
                im = ax.imshow(absd, cmap="magma", vmin=0, vmax=hi)
                ax.set_title(f"frame {ctx.frame}, {label}\n{title}", fontsize=8)
                ax.axis("off")
                fig.colorbar(im, ax=ax, fraction=0.046)
            nonzero = d[d != 0]
            ax = axes[1, 0]
            if nonzero.size:
                ax.hist(nonzero, bins=min(101, 2 * own + 1), color="#444")
                ax.set_yscale("log")
            ax.set_title(f"histogram without the zero bin: {nonzero.size} altered pixels "
                         f"({100 * nonzero.size / d.size:.2f} %)", fontsize=8)
            ax.set_xlabel("received - sent [ADU]")
        else:
            axes[0, 0].text(0.5, 0.5, "no difference image for this frame", ha="center")
        ax = axes[1, 1]
        by_codec: dict[str, list] = {}
        for p in r.get("rd", []):
            by_codec.setdefault(p["codec"], []).append(p)
        for codec, pts in by_codec.items():
            pts = sorted((p for p in pts if p["psnr_db"] is not None), key=lambda p: p["bpp"])
            ax.plot([p["bpp"] for p in pts], [p["psnr_db"] for p in pts], "o-", ms=4, label=codec)
        if r["psnr_db_mean"] is not None:
            ax.plot([r["bpp"]], [r["psnr_db_mean"]], "r*", ms=12, label=f"sent: {r['codec']}")
        else:
            ax.axvline(r["bpp"], color="r", ls="--", label=f"sent: {r['codec']} (lossless)")
        ax.set_xscale("log")
        ax.set_xlabel("bits per pixel")
        ax.set_ylabel("PSNR [dB]")
        ax.set_title("rate-distortion (lossless settings not drawn)", fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        self.plot.draw()
