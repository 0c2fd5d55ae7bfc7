"""Readable tick labels, for every figure of the report and of the GUI.

Log axes are where labels collide: over less than about two decades matplotlib labels the minor ticks
too (``2×10⁰ 3×10⁰ 4×10⁰ 6×10⁰ ...``) and on a narrow panel those run into each other. Two pieces:

- :func:`log_axis` puts an axis on a log scale with decade labels and, only where the axis spans too
  few decades to have two of them, plain-number minor labels (the one call every figure uses
  instead of ``set_xscale("log")``);
- :func:`declutter` draws the figure and hides, per axis, each tick label whose rendered extent
  overlaps a label already kept (decades first), so what is left never overlaps whatever the panel
  size, and :func:`overlapping_tick_labels` is the check itself (tests use it on every figure).

:func:`pipeline.report.figure_png` declutters every report figure before saving it; the GUI's plot
panes (``app.plots.PlotPane``) declutter on each draw. matplotlib is imported inside the functions.
"""

from __future__ import annotations

PAD_PX = 2.0  # labels closer than this (in pixels) count as touching


def log_axis(ax, which: str = "x") -> None:
    """Log scale on ``ax``'s ``which`` axis (``"x"`` or ``"y"``) with labels that do not crowd.

    Decades are labelled (``10⁻¹ 10⁰ 10¹``); minor ticks get short plain-number labels: at 2 and 5
    (``0.2 0.5 2 5``) when fewer than two decades are in view, every one (``0.7 0.8 0.9 2``) when the
    view spans a factor of 4 or less, otherwise none. :func:`declutter` removes what
    still overlaps on a small panel.
    """
    from matplotlib.ticker import LogFormatterSciNotation, LogLocator

    (ax.set_xscale if which == "x" else ax.set_yscale)("log")
    axis = ax.xaxis if which == "x" else ax.yaxis
    axis.set_major_locator(LogLocator(base=10.0, numticks=12))
    axis.set_major_formatter(LogFormatterSciNotation(base=10.0))
    axis.set_minor_locator(LogLocator(base=10.0, subs=tuple(range(2, 10)), numticks=12))
    axis.set_minor_formatter(_MinorFormatter())


def _MinorFormatter():
    """A minor-tick formatter: ``%g`` labels at 2 and 5 of a decade when < 2 decades are in view."""
    import math

    from matplotlib.ticker import Formatter

    class MinorFormatter(Formatter):
        def __call__(self, x, pos=None):
            lo, hi = sorted(abs(v) for v in self.axis.get_view_interval())
            if lo <= 0 or hi <= 0 or x <= 0:
                return ""
            decades = math.log10(hi / lo)
            if decades >= 2.0:
                return ""
            if decades < 0.6:  # a factor of 4 or less: maybe no decade in view, label every minor tick
                return f"{x:.3g}"
            mantissa = round(x / 10 ** math.floor(math.log10(x) + 1e-9), 6)
            return f"{x:g}" if mantissa in (2.0, 5.0) else ""

    return MinorFormatter()


def _tick_labels(axis, renderer):
    """(label, is_major, extent) of each visible, non-empty tick label of ``axis``, majors first."""
    out = []
    for major, ticks in ((True, axis.get_major_ticks()), (False, axis.get_minor_ticks())):
        lo, hi = sorted(axis.get_view_interval())
        locs = axis.get_majorticklocs() if major else axis.get_minorticklocs()
        for tick, loc in zip(ticks, locs):
            if not lo <= loc <= hi:
                continue
            for label in (tick.label1, tick.label2):
                if label.get_visible() and label.get_text().strip():
                    out.append((label, major, label.get_window_extent(renderer)))
    return out


def _overlap(a, b, pad: float = PAD_PX) -> bool:
    return a.x0 < b.x1 + pad and b.x0 < a.x1 + pad and a.y0 < b.y1 + pad and b.y0 < a.y1 + pad


def _axes_axis(fig):
    for ax in fig.get_axes():
        if not ax.get_visible() or not ax.axison:
            continue
        yield ax.xaxis
        yield ax.yaxis


def overlapping_tick_labels(fig, renderer=None) -> list[tuple[str, str]]:
    """Pairs of tick label texts on one axis of ``fig`` whose rendered extents overlap (empty: readable).

    Draws the figure first when no ``renderer`` is given (so the extents are the ones saved).
    """
    if renderer is None:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
    pairs = []
    for axis in _axes_axis(fig):
        labels = _tick_labels(axis, renderer)
        for i in range(len(labels)):
            for j in range(i + 1, len(labels)):
                if labels[i][0] is not labels[j][0] and _overlap(labels[i][2], labels[j][2], pad=0.0):
                    pairs.append((labels[i][0].get_text(), labels[j][0].get_text()))
    return pairs


def declutter(fig, renderer=None) -> int:
    """Hide each tick label that overlaps one already kept on the same axis; returns how many were hidden.

    Majors are kept before minors, and along the axis in order, so the decade labels survive.
    With no ``renderer`` the figure is drawn first (pass the draw event's renderer from a draw callback).
    """
    if renderer is None:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
    hidden = 0
    for axis in _axes_axis(fig):
        kept = []
        labels = _tick_labels(axis, renderer)
        vertical = axis.axis_name == "y"
        labels.sort(key=lambda item: (not item[1], item[2].y0 if vertical else item[2].x0))
        for label, _, extent in labels:
            if any(_overlap(extent, other) for other in kept):
                label.set_visible(False)
                _hidden(fig).append(label)
                hidden += 1
            else:
                kept.append(extent)
    return hidden


def _hidden(fig) -> list:
    if not hasattr(fig, "_sispo_hidden_ticks"):
        fig._sispo_hidden_ticks = []
    return fig._sispo_hidden_ticks


def reset(fig) -> None:
    """Show the labels :func:`declutter` hid (before a redraw at a new size re-decides what fits)."""
    for label in _hidden(fig):
        label.set_visible(True)
    _hidden(fig).clear()
