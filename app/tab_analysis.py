"""Performance and Study result tabs, and helpers the Reconstruction tab (app/tab_reconstruction.py) shares."""

from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QComboBox, QHBoxLayout, QLabel, QSplitter, QTableWidget, QVBoxLayout, QWidget

from . import results
from .plots import PlotPane, fill_table

NOT_RUN = "not run yet for these parameters"


def stage_note(ctx, name: str) -> str:
    """'' when the stage has a result; otherwise why not (not in this version, or not run yet)."""
    if ctx.states is None:
        return "no project"
    if name not in ctx.states:
        return f"{name}: not available in this version"
    state = ctx.states[name]
    if state.error:
        return f"{name}: {state.error}"
    return "" if state.entry is not None else f"{name}: {NOT_RUN}"


def load_ply(path, scalars: tuple[str, ...]):
    """A PLY as pyvista mesh and the first of ``scalars`` it carries (None if none); None when absent."""
    if not path.is_file():
        return None
    from viewer.ply import ply_mesh

    mesh = ply_mesh(path)
    name = next((s for s in scalars if s in mesh.point_data), None)
    return mesh, name


SCORE_KEYS = (("accuracy_median_m", "accuracy median [m]"), ("accuracy_p95_m", "accuracy p95 [m]"),
              ("completeness_observed", "completeness observed"), ("fscore", "F observed"),
              ("fscore_all", "F whole surface"))


def score_rows(result: dict) -> list[list]:
    """The evaluation's three scores first: what was scored and how it was chosen, then mission (the
    headline), shape (with the truth fit's shift and rotation) and bound, mesh and sparse."""
    scores = result.get("scores")
    if not scores:
        return []
    choice = result.get("choice") or {}
    rows = [["scored model", f"{result.get('chosen')} ({result.get('scored_model')})"],
            ["how chosen", choice.get("how", "")],
            ["observed surface (lit and seen)", result.get("observed_fraction")]]
    for score in ("mission", "shape", "bound"):
        sc = scores.get(score) or {}
        for product in ("mesh", "sparse"):
            m = sc.get(product)
            if m is None:
                continue
            label = f"{score} ({product}{', headline' if score == 'mission' else ''})"
            rows += [[f"{label}: {name}", m.get(key)] for key, name in SCORE_KEYS]
            fit = sc.get(f"{product}_fit")
            if score == "shape" and fit:
                rows += [[f"{label}: fit shift [m]", fit.get("shift_m")],
                         [f"{label}: fit rotation [deg]", fit.get("rotation_deg")]]
        if sc.get("note"):
            rows.append([score, sc["note"]])
        if score == "bound" and sc.get("label"):
            rows.append(["bound", sc["label"]])
    return rows


def candidate_speed_error(states: dict) -> list[tuple[str, float, float]]:
    """(mapper, seconds, median accuracy [m]) of each reconstruction candidate that evaluate scored."""
    rec, ev = states.get("reconstruct"), states.get("evaluate")
    if rec is None or rec.entry is None or ev is None or ev.entry is None:
        return []
    scored = (ev.entry.result or {}).get("candidates") or {}
    out = []
    for cand in (rec.entry.result or {}).get("candidates", []):
        metrics = (scored.get(cand.get("name")) or {}).get("metrics") or {}
        if cand.get("seconds") is not None and metrics.get("accuracy_median_m") is not None:
            out.append((cand["name"], float(cand["seconds"]), float(metrics["accuracy_median_m"])))
    return out


class PerformanceTab(QWidget):
    """Speed against error: codec settings (encode time vs PSNR), reconstruction candidates, stage times."""

    title = "Performance"

    def __init__(self, parent=None):
        super().__init__(parent)
        self.note = QLabel("")
        self.plot = PlotPane(size=(9.0, 4.0))
        layout = QVBoxLayout(self)
        layout.addWidget(self.note)
        layout.addWidget(self.plot, 1)
        self.filled = False

    def update_results(self, ctx) -> None:
        """Draw the plots from the current results and the last run's stage times."""
        fig = self.plot.fresh_figure()
        ax_codec, ax_recon, ax_time = fig.subplots(1, 3)
        drawn = 0
        comp = ctx.states.get("compress") if ctx.states else None
        if comp is not None and comp.entry is not None:
            settings: dict[str, list] = {}
            for row in results.per_frame_metrics(ctx.cache, comp.entry):
                item = results.item_entry(ctx.cache, comp.entry, row["frame"])
                for p in item.result.get("rd", []):
                    settings.setdefault(f"{p['codec']}@{p['level']:g}", []).append(p)
            for label, pts in settings.items():
                psnr = [p["psnr_db"] for p in pts if p["psnr_db"] is not None]
                if psnr:
                    enc = sum(p["encode_s"] for p in pts) / len(pts)
                    ax_codec.scatter([1e3 * enc], [sum(psnr) / len(psnr)], s=18)
                    ax_codec.annotate(label, (1e3 * enc, sum(psnr) / len(psnr)), fontsize=6)
                    drawn += 1
        ax_codec.set_xlabel("encode time per frame [ms]")
        ax_codec.set_ylabel("PSNR [dB]")
        ax_codec.set_title("codec settings: speed against error", fontsize=8)
        ax_codec.grid(alpha=0.3)
        rec = ctx.states.get("reconstruct") if ctx.states else None
        for name, seconds, error in candidate_speed_error(ctx.states or {}):
            ax_recon.scatter([seconds], [error], s=18)
            ax_recon.annotate(name, (seconds, error), fontsize=6)
            drawn += 1
        ax_recon.set_ylabel("sparse accuracy, median [m]")
        ax_recon.set_title("reconstruction candidates: time against error" if rec is not None
                           else "reconstruction: not available in this version", fontsize=8)
        ax_recon.set_xlabel("time [s]")
        ax_recon.grid(alpha=0.3)
        records = ctx.last_records or []
        if records:
            ax_time.barh([r.name for r in records], [r.seconds for r in records],
                         color=["#9e9e9e" if r.cache_hit else "#1f77b4" for r in records])
            ax_time.invert_yaxis()
            drawn += 1
        ax_time.set_xlabel("wall time of the last run [s] (grey: from cache)")
        ax_time.set_title("stage times", fontsize=8)
        self.note.setText("" if drawn else "No results yet: run the project (F5).")
        self.plot.draw()
        self.filled = drawn > 0
        self.candidates_drawn = len(candidate_speed_error(ctx.states or {}))


class StudyTab(QWidget):
    """One row per study run (sortable), and a metric plotted against a parameter."""

    title = "Study"

    def __init__(self, parent=None):
        super().__init__(parent)
        self.note = QLabel("")
        self.table = QTableWidget()
        self.table.setSortingEnabled(True)
        self.x_axis = QComboBox()
        self.y_axis = QComboBox()
        self.plot = PlotPane(size=(6.0, 3.5))
        top = QHBoxLayout()
        top.addWidget(self.note, 1)
        top.addWidget(QLabel("plot"))
        top.addWidget(self.y_axis)
        top.addWidget(QLabel("against"))
        top.addWidget(self.x_axis)
        split = QSplitter(Qt.Vertical)
        split.addWidget(self.table)
        split.addWidget(self.plot)
        layout = QVBoxLayout(self)
        layout.addLayout(top)
        layout.addWidget(split, 1)
        self.x_axis.currentTextChanged.connect(lambda _: self._draw())
        self.y_axis.currentTextChanged.connect(lambda _: self._draw())
        self._rows: list[dict] = []
        self.filled = False

    def update_results(self, ctx) -> None:
        """Rebuild the table from the study's runs and their cached results."""
        from pipeline.project import ProjectError
        from pipeline.project.study import expand_study
        from pipeline.staleness import stage_states

        if ctx.project is None:
            return
        try:
            runs = expand_study(ctx.project)
        except ProjectError as exc:
            self.note.setText(f"study: {exc}")
            return
        self._rows = []
        for run in runs:
            states = ctx.states if len(runs) == 1 else stage_states(run.project, ctx.graph, ctx.cache)
            row = {"run": run.run_id, **{k: results.format_axis(v) for k, v in run.overrides.items()}}
            row["stages done"] = f"{sum(s.entry is not None for s in states.values())}/{len(states)}"
            for name, state in states.items():
                if state.entry is not None and name != "scene":
                    result = state.entry.result or {}
                    source = result.get("metrics", result) if name == "evaluate" else result
                    if name == "evaluate" and result.get("scored_model"):  # the headline is the mission score
                        row["evaluate.scored_model"] = result["scored_model"]
                    row.update({f"{name}.{k}": v for k, v in results.flat_numbers(source).items()
                                if not k.startswith(("noise_check", "downlink"))})
            self._rows.append(row)
        headers = list(dict.fromkeys(k for row in self._rows for k in row))
        fill_table(self.table, headers, [[row.get(h) for h in headers] for row in self._rows])
        axes = list(runs[0].overrides) if runs and runs[0].overrides else ["run"]
        metrics = [h for h in headers if any(isinstance(r.get(h), float) for r in self._rows)]
        for combo, names in ((self.x_axis, axes), (self.y_axis, metrics)):
            keep = combo.currentText()
            combo.blockSignals(True)
            combo.clear()
            combo.addItems(names)
            if keep in names:
                combo.setCurrentText(keep)
            elif combo is self.y_axis and "compress.psnr_db_mean" in names:
                combo.setCurrentText("compress.psnr_db_mean")
            combo.blockSignals(False)
        done = sum(1 for r in self._rows if len(r) > len(axes) + 2)
        self.note.setText(f"{len(runs)} runs ({ctx.project.model.study.mode}), {done} with results"
                          if len(runs) > 1 else "No study axes: one run (add [study.axes] to sweep parameters).")
        self.filled = done > 0
        self._draw()

    def _draw(self) -> None:
        x_name, y_name = self.x_axis.currentText(), self.y_axis.currentText()
        fig = self.plot.fresh_figure()
        ax = fig.add_subplot(111)
        pts = [(r.get(x_name), r.get(y_name)) for r in self._rows if isinstance(r.get(y_name), float)]
        if pts:
            xs = [p[0] for p in pts]
            numeric = all(isinstance(x, (int, float)) for x in xs)
            ax.plot(xs if numeric else [str(x) for x in xs], [p[1] for p in pts], "o", ms=5)
            ax.set_xlabel(x_name)
            ax.set_ylabel(y_name)
            ax.grid(alpha=0.3)
        self.plot.draw()
