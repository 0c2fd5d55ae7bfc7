"""Frames and Compression result tabs."""

from __future__ import annotations

import numpy as np
from PySide6.QtWidgets import (QComboBox, QHBoxLayout, QLabel, QSplitter, QTableWidget, QVBoxLayout, QWidget)
from PySide6.QtCore import Qt

from . import compression_results as cr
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
    """One codec setting at a time (the sent one or any rate-distortion setting): its headline and per-frame
    table, and for the current frame the differences (fixed and own scale, histogram without the zero bin),
    the decoded frame, or original | decoded | difference side by side; the rate-distortion curves with the
    sent and the chosen settings marked."""

    title = "Compression"
    VIEWS = ("differences", "decoded frame", "original | decoded | difference")

    def __init__(self, parent=None):
        super().__init__(parent)
        self.plot = PlotPane(size=(9.0, 5.0))
        self.table = QTableWidget()
        self.table.setSortingEnabled(True)
        self.summary = QLabel("")
        self.summary.setWordWrap(True)
        self.setting = QComboBox()
        self.setting.setToolTip("codec setting shown: the headline, the per-frame table and the images follow it "
                                "(the sent one, or a rate-distortion setting applied to the composed frame)")
        self.setting.currentIndexChanged.connect(lambda _: self._setting_changed())
        self.view = QComboBox()
        self.view.addItems(list(self.VIEWS))
        self.view.setToolTip("what the current frame shows for the chosen setting")
        self.view.currentIndexChanged.connect(lambda _: self._redraw())
        self._settings: list = []
        self._fixed = ("", 1)
        self.shown_difference = None
        self.shown_decoded = None
        self.shown_original = None
        self.shown_summary: dict | None = None
        self._ctx = None
        split = QSplitter(Qt.Vertical)
        split.addWidget(self.plot)
        split.addWidget(self.table)
        split.setSizes([600, 250])
        top = QHBoxLayout()
        top.addWidget(self.summary, 1)
        top.addWidget(QLabel("setting"))
        top.addWidget(self.setting)
        top.addWidget(QLabel("view"))
        top.addWidget(self.view)
        layout = QVBoxLayout(self)
        layout.addLayout(top)
        layout.addWidget(split, 1)
        self.filled = False
        self._table_key = None

    def update_results(self, ctx) -> None:
        """Draw the chosen setting's headline, table and the current frame's images."""
        state = ctx.states.get("compress") if ctx.states else None
        if state is None or state.entry is None:
            self.summary.setText("Compression: not run yet for these parameters.")
            self.plot.fresh_figure()
            self.plot.draw()
            fill_table(self.table, [], [])
            self.filled, self._table_key, self.shown_summary = False, None, None
            return
        self._ctx = ctx
        choices = results.settings(ctx.project.model)
        if choices != self._settings:
            self._settings = choices
            self.setting.blockSignals(True)
            self.setting.clear()
            self.setting.addItems([cr.setting_label(c, lv) + (" (sent)" if i == 0 else "")
                                   for i, (c, lv) in enumerate(choices)])
            self.setting.blockSignals(False)
        self._show_setting(ctx, state.entry)
        self._draw(ctx, state.entry)
        self.filled = True

    def _show_setting(self, ctx, entry) -> None:
        """Headline and per-frame table of the chosen setting (the table does not depend on the frame)."""
        index = max(0, self.setting.currentIndex())
        self.shown_summary = cr.summary(ctx.cache, entry, self._settings, index, ctx.project.model.instrument.bit_depth)
        self.summary.setText(cr.headline(self.shown_summary))
        key = (entry.key, index)
        if self._table_key != key:
            rows = cr.per_frame(ctx.cache, entry, self._settings, index)
            headers = list(rows[0]) if rows else []
            fill_table(self.table, headers, [[row.get(h) for h in headers] for row in rows])
            self._table_key = key

    def _setting_changed(self) -> None:
        state = self._ctx.states.get("compress") if self._ctx and self._ctx.states else None
        if state is not None and state.entry is not None:
            self._show_setting(self._ctx, state.entry)
            self._draw(self._ctx, state.entry)

    def _redraw(self) -> None:
        state = self._ctx.states.get("compress") if self._ctx and self._ctx.states else None
        if state is not None and state.entry is not None:
            self._draw(self._ctx, state.entry)

    def _draw(self, ctx, entry) -> None:
        fig = self.plot.fresh_figure()
        index = self.setting.currentIndex()
        got = cr.decoded_frame(ctx.cache, ctx.states, ctx.frame, None if index <= 0 else self._settings[index])
        self.shown_original = self.shown_decoded = self.shown_difference = None
        view = self.view.currentText()
        if got is None:
            ax_rd = fig.subplots(1, 2)
            ax_rd[0].text(0.5, 0.5, "no decoded image for this frame", ha="center")
            ax_rd[0].axis("off")
            self._draw_rd(ax_rd[1], entry)
            self.plot.draw()
            return
        original, decoded, label = got
        d = decoded.astype(np.int64) - original.astype(np.int64)
        self.shown_original, self.shown_decoded, self.shown_difference = original, decoded, d
        absd = np.abs(d)
        own = max(1, int(absd.max()))
        hi = float(max(int(original.max()), int(decoded.max()), 1))  # one scale for original and decoded
        bits = ctx.project.model.instrument.bit_depth
        if view == "differences":
            axes = fig.subplots(2, 2)
            if self._fixed[0] != entry.key:
                self._fixed = (entry.key, max(1, results.largest_error(ctx.cache, entry)))
            fixed = self._fixed[1]
            for ax, top, title in ((axes[0, 0], fixed, f"|diff| fixed scale 0-{fixed} (all frames, all settings)"),
                                   (axes[0, 1], own, f"|diff| own scale 0-{own}")):
                im = ax.imshow(absd, cmap="magma", vmin=0, vmax=top)
                ax.set_title(f"frame {ctx.frame}, {label}\n{title}", fontsize=8)
                ax.axis("off")
                fig.colorbar(im, ax=ax, fraction=0.046)
            self._draw_histogram(axes[1, 0], d, own)
            self._draw_rd(axes[1, 1], entry)
        elif view == "decoded frame":
            grid = fig.add_gridspec(1, 3)
            ax = fig.add_subplot(grid[0, :2])
            ax.imshow(results.stretch(decoded, "asinh", 0.0, hi), cmap="gray", vmin=0, vmax=1)
            ax.set_title(f"frame {ctx.frame}, {label}: decoded (asinh stretch, 0-{hi:g} ADU of {2 ** bits - 1})",
                         fontsize=8)
            ax.axis("off")
            self._draw_rd(fig.add_subplot(grid[0, 2]), entry)
        else:
            axes = fig.subplots(2, 3)
            for ax, img, title in ((axes[0, 0], original, f"frame {ctx.frame}: original (composed, as sent)"),
                                   (axes[0, 1], decoded, f"decoded: {label}")):
                ax.imshow(results.stretch(img, "asinh", 0.0, hi), cmap="gray", vmin=0, vmax=1)
                ax.set_title(f"{title}\nasinh, 0-{hi:g} ADU", fontsize=8)
                ax.axis("off")
            im = axes[0, 2].imshow(d, cmap="coolwarm", vmin=-own, vmax=own)
            axes[0, 2].set_title(f"decoded - original [ADU]\n(symmetric, ±{own})", fontsize=8)
            axes[0, 2].axis("off")
            fig.colorbar(im, ax=axes[0, 2], fraction=0.046)
            self._draw_histogram(axes[1, 0], d, own)
            axes[1, 1].axis("off")
            self._draw_rd(axes[1, 2], entry)
        self.plot.draw()

    @staticmethod
    def _draw_histogram(ax, d, own) -> None:
        nonzero = d[d != 0]
        if nonzero.size:
            ax.hist(nonzero, bins=min(101, 2 * own + 1), color="#444")
            ax.set_yscale("log")
        ax.set_title(f"histogram without the zero bin: {nonzero.size} altered pixels "
                     f"({100 * nonzero.size / d.size:.2f} %)", fontsize=8)
        ax.set_xlabel("received - sent [ADU]")

    def _draw_rd(self, ax, entry) -> None:
        r = entry.result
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
        s = self.shown_summary
        if s is not None and not s["sent"]:
            if s["psnr_db_mean"] is not None:
                ax.plot([s["bpp"]], [s["psnr_db_mean"]], "o", ms=13, mfc="none", mec="k", mew=1.5,
                        label=f"shown: {cr.setting_label(s['codec'], s['level'])}")
            else:
                ax.axvline(s["bpp"], color="k", ls=":", label=f"shown: {cr.setting_label(s['codec'], s['level'])} "
                                                              "(lossless)")
        ax.set_xscale("log")
        from matplotlib.ticker import NullFormatter

        ax.xaxis.set_minor_formatter(NullFormatter())  # labelled decades only: minor labels overlapped
        ax.set_xlabel("bits per pixel")
        ax.set_ylabel("PSNR [dB]")
        ax.set_title("rate-distortion (lossless settings not drawn)", fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
