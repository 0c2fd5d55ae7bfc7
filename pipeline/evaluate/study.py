"""Study figures of the evaluation: reconstruction accuracy and completeness against the data volume sent.

This is the figure the thesis could not draw: for each setting of the non-compression axes (body size,
fly-by distance, ...), one line through the codec settings, data volume on the x axis.

Runs are compared on their headline score (``metrics``): the *mission* score of the chosen model. A run
whose every SfM model was rejected is scored on the exact-pose bound instead; its ``scored_model`` is in
the table and its points are drawn hollow, so that "exact poses against SfM poses" is never read as
"lossless against lossy".
"""

from __future__ import annotations

from .. import report as rep


def _scored(points):
    """(point, compress result, evaluation metrics) of the study points that were scored.

    ``points`` are :class:`pipeline.stage.StudyPoint` (run id, label, overrides, entries by stage).
    """
    for p in points:
        comp, ev = p.entries.get("compress"), p.entries.get("evaluate")
        if comp is None or ev is None or not ev.result.get("enabled"):
            continue
        yield p, comp.result, ev.result["metrics"]


def scored_model(point) -> str:
    """Which model a run's headline score is of: ``mission``, ``bound`` or ``reference``."""
    return point.entries["evaluate"].result.get("scored_model", "mission")


def _points(points) -> dict[str, list[tuple[float, float, float, bool]]]:
    groups: dict[str, list[tuple[float, float, float, bool]]] = {}
    for p, c, m in _scored(points):
        others = ", ".join(f"{k}={v}" for k, v in p.overrides.items() if not k.startswith("compression"))
        groups.setdefault(others or "all", []).append(
            (c["bytes"], m["accuracy_median_pct_R"], 100.0 * m["completeness_observed"], scored_model(p) == "mission"))
    return groups


def accuracy_volume_figure(points) -> bytes | None:
    """Two panels: median accuracy [% R] and observed completeness [%] against bytes sent (mission score;
    hollow markers: runs scored on the exact-pose bound because every SfM model was rejected)."""
    groups = _points(points)
    if not groups:
        return None
    fig = rep.new_figure(10.0, 4.0)
    ax_acc, ax_comp = fig.add_subplot(121), fig.add_subplot(122)
    for label, pts in sorted(groups.items()):
        pts.sort()
        x = [p[0] for p in pts]
        for ax, k in ((ax_acc, 1), (ax_comp, 2)):
            line, = ax.plot(x, [p[k] for p in pts], "-", label=label)
            mission = [p for p in pts if p[3]]
            other = [p for p in pts if not p[3]]
            ax.plot([p[0] for p in mission], [p[k] for p in mission], "o", ms=4, color=line.get_color())
            ax.plot([p[0] for p in other], [p[k] for p in other], "o", ms=5, mfc="none", color=line.get_color(),
                    label="bound (no SfM model)" if other and k == 2 else None)
    for ax, ylabel in ((ax_acc, "accuracy, median [% of R] (mission score)"), (ax_comp, "completeness of the observed surface [%]")):
        rep.log_axis(ax, "x")
        ax.set_xlabel("data volume sent [bytes]")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    rep.log_axis(ax_acc, "y")
    ax_comp.legend(fontsize=6)
    return rep.figure_png(fig)


def study_rows(points) -> list[list]:
    """Table rows: run, parameters, scored model, bytes sent, accuracy, completeness, F-score (observed, all)."""
    return [[p.run_id, p.label, scored_model(p), f"{c['bytes']:,}", f"{m['accuracy_median_pct_R']:.3f}",
             f"{100 * m['completeness_observed']:.1f}", f"{m['fscore']:.3f}", f"{m.get('fscore_all', float('nan')):.3f}"]
            for p, c, m in _scored(points)]
