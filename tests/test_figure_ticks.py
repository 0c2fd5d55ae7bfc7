"""Tick labels never overlap on an axis: the check itself (it must catch a crowded axis), the shared
log-axis helper, the report figures that runs without a study draw (the real run of
test_terminal_output checks those), the study figures and the GUI's plot pane."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from pipeline import figure_ticks as ft
from pipeline import report as rep


def _capture(monkeypatch) -> list:
    """Record, for each figure saved by :func:`pipeline.report.figure_png`, the overlaps before and after
    declutter (the check runs on the real rendered figure, as saved)."""
    seen = []
    real = ft.declutter

    def wrapped(fig, renderer=None):
        before = ft.overlapping_tick_labels(fig)
        hidden = real(fig, renderer)
        seen.append({"before": before, "hidden": hidden, "after": ft.overlapping_tick_labels(fig),
                     "axes": len(fig.get_axes())})
        return hidden

    monkeypatch.setattr(ft, "declutter", wrapped)
    return seen


def test_the_check_fails_on_a_deliberately_crowded_axis():
    fig = rep.new_figure(2.0, 1.5)
    ax = fig.add_subplot(111)
    ax.plot(np.arange(100), np.arange(100))
    ax.set_xticks(np.arange(0, 100, 2))  # 50 labels on a 2-inch axis
    pairs = ft.overlapping_tick_labels(fig)
    assert len(pairs) > 10
    assert ft.declutter(fig) > 10
    assert ft.overlapping_tick_labels(fig) == []
    ft.reset(fig)  # shown again: the crowding comes back, so the check sees real extents
    assert ft.overlapping_tick_labels(fig)


def test_matplotlibs_default_log_axis_overlaps_and_the_helper_does_not():
    # half a decade on a narrow panel: the default labels 3x10^-1 ... 2x10^0 run into each other
    fig = rep.new_figure(3.0, 2.0)
    ax = fig.add_subplot(111)
    ax.loglog([0.3, 3.0], [1.0, 2.0])
    assert ft.overlapping_tick_labels(fig)
    fig = rep.new_figure(3.0, 2.0)
    ax = fig.add_subplot(111)
    ax.plot([0.3, 3.0], [1.0, 2.0])
    rep.log_axis(ax, "x")
    rep.log_axis(ax, "y")
    assert ft.overlapping_tick_labels(fig) == []
    fig.canvas.draw()
    labels = [t.get_text() for t in ax.yaxis.get_minorticklabels() if t.get_text()]
    assert "2" in labels  # under two decades: the plain-number minor labels are there


def test_render_noise_figure_above_target_is_readable_and_warns(monkeypatch):
    from pipeline.render.noise_check import excess_warning, figure

    seen = _capture(monkeypatch)
    titles = []
    real_png = rep.figure_png

    def keep_title(fig, dpi=110):
        titles.append(fig.get_axes()[0].get_title())
        return real_png(fig, dpi)

    monkeypatch.setattr(rep, "figure_png", keep_title)
    check = {"frame": "f0020", "shot_noise_rel": 0.02, "target_rel": 0.0066,
             "points": [{"spp": 1, "seconds": 0.8, "noise_rel": 0.061}, {"spp": 4, "seconds": 1.1, "noise_rel": 0.027}]}
    png = figure(check)
    assert png.startswith(b"\x89PNG")
    assert seen[-1]["after"] == []
    assert titles[-1].startswith("ABOVE TARGET: render noise 4.1x the target")
    text = excess_warning(check)
    assert "4.1x its target 0.66 %" in text and "render.noise_fraction = 0.33 x the sensor's shot noise 2.00 %" in text
    below = {**check, "points": [{"spp": 64, "seconds": 9.0, "noise_rel": 0.005}]}
    assert excess_warning(below) is None
    figure(below)
    assert titles[-1] == ""


def _study_points():
    points = []
    for k, (nbytes, acc, comp) in enumerate([(2e5, 0.6, 70.0), (9e4, 0.9, 65.0), (3e4, 2.5, 40.0)]):
        compress = SimpleNamespace(result={"bytes": nbytes, "bpp": 8 * nbytes / (40 * 320 * 256), "psnr_db_mean": 40.0 - k,
                                           "codec": "jpeg", "level": 95 - 20 * k})
        evaluate = SimpleNamespace(result={"enabled": True, "scored_model": "mission",
                                           "metrics": {"accuracy_median_pct_R": acc, "completeness_observed": comp / 100}})
        points.append(SimpleNamespace(overrides={"compression.level": 95 - 20 * k}, run_id=f"r{k}", label=f"r{k}",
                                      entries={"compress": compress, "evaluate": evaluate}))
    return points


def test_study_figures_have_no_overlapping_tick_labels(monkeypatch):
    from pipeline.evaluate.study import accuracy_volume_figure
    from pipeline.stages.compress import CompressStage

    seen = _capture(monkeypatch)
    assert accuracy_volume_figure(_study_points())
    assert CompressStage().study_report(_study_points())
    assert len(seen) == 2 and all(s["after"] == [] for s in seen), seen


def test_compression_figures_have_no_overlapping_tick_labels(monkeypatch):
    from pipeline.compress.figures import difference_figure, rd_figure

    seen = _capture(monkeypatch)
    rng = np.random.default_rng(1)
    frame = (rng.random((48, 64)) * 200).astype(np.uint8)
    difference_figure(frame, [("png", 6), ("jpeg", 50.0), ("jpeg", 95.0)])
    rd = [{"codec": "jpeg", "level": q, "bpp": b, "psnr_db": p, "ssim": s}
          for q, b, p, s in ((95, 0.41, 48.1, 0.99), (75, 0.17, 40.5, 0.97), (50, 0.13, 38.3, 0.96))]
    rd_figure({"rd": rd, "psnr_db_mean": None, "ssim_mean": 1.0, "bpp": 0.6, "codec": "png"})
    assert len(seen) == 2 and all(s["after"] == [] for s in seen), seen


@pytest.mark.gui
def test_gui_plot_pane_declutters_on_draw(qtbot):
    from app.plots import PlotPane

    pane = PlotPane(size=(3.0, 2.0))
    qtbot.addWidget(pane)
    pane.resize(300, 200)
    pane.show()
    fig = pane.fresh_figure()
    ax = fig.add_subplot(111)
    ax.loglog([0.3, 3.0], [1.0, 2.0])  # matplotlib's default log labels, as a tab that does not use the helper
    pane.canvas.draw()
    qtbot.wait(200)
    assert ft.overlapping_tick_labels(fig, pane.canvas.get_renderer()) == []
