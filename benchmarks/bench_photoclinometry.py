"""Photoclinometry benchmark: stereo-only against refined, over phase angle and surface texture.

Each case is the quick example (780 m body, 20 km fly-by at 1 km/s, navigation knowledge of 10 arcsec
and 1 km) at a small size that fits 2 shared cores: ``--frames`` frames over 20 s, 320x256 px, 80 mm
focal length, SGBM dense stereo, meshes decimated to 10000 faces, 12 frames for the refinement (every
fourth held out), 20000 evaluation samples, lossless PNG, and
``reconstruction.refine = "photoclinometry"``. The phase at closest approach is set through
``encounter.side = "b_plane_angle"`` (the angle solved from the scene's minimum phase); textures:
``smooth`` (procedural body, no albedo texture), ``albedo`` (procedural, albedo_variation 0.3) and
``steins`` (the shipped Šteins model scaled to 780 m, albedo_variation 0.1). One run per case scores
both meshes (the evaluate stage scores the stereo mesh and the refined one); "result" is what the
stage's held-out check kept. CPU seconds: this process and its children (Blender), all threads.

Goal (issue 22): at phase 30-80 deg on the low-texture bodies (smooth, steins), the median accuracy
(median distance to the truth) at least 30 % lower than stereo alone, observed completeness (within
1 % R) >= 90 %, and no case's result worse than stereo by more than 5 %. Judged on the shape score (see
:func:`goal`); the mission score is in every row.

``--table JSON`` prints the table of a finished run again (no computation).

Usage: ``python benchmarks/bench_photoclinometry.py [--phases 10,40,80,110] [--textures smooth,albedo,steins]
[--frames 20] [--out build/bench/photoclinometry.json] [--cache build/bench/cache-photoclinometry]``
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.batch import run_batch  # noqa: E402
from pipeline.fsutil import atomic_write_text  # noqa: E402
from pipeline.project import load_project  # noqa: E402

EXAMPLE = ROOT / "resources" / "examples" / "quick.sispo"
TEXTURES = {"smooth": {"body.albedo_variation": 0.0},
            "albedo": {"body.albedo_variation": 0.3},
            "steins": {"body.shape": "steins", "body.albedo_variation": 0.1}}
LOW_TEXTURE = ("smooth", "steins")
GOAL = {"phase_range_deg": (30.0, 80.0), "median_error_drop": 0.30, "completeness_observed": 0.90,
        "worst_case_increase": 0.05}


def _cpu() -> float:
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _project(folder: Path, frames: int, changes: dict) -> Path:
    base = load_project(EXAMPLE)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "bench.sispo"
    base.with_changes({"sampling.frames": frames, "sampling.duration": "20 s", "instrument.focal_length": "80 mm",
                       "compression.rd": [], "reconstruction.dense": "sgbm", "reconstruction.mesh_max_faces": 10000,
                       "reconstruction.refine_frames": 12, "evaluation.sample_points": 20000,
                       "reconstruction.refine": "photoclinometry", "output.dir": "out", **changes}).save(path)
    return path


def _min_phase(root: Path, cache: Path, frames: int, texture: dict) -> float:
    """The phase at closest approach with the impact parameter on the sunny side (the smallest there is)."""
    from pipeline.batch import run_batch as run

    path = _project(root / "phase0", frames, {**texture, "encounter.side": "b_plane_angle",
                                              "encounter.b_plane_angle": "0 deg"})
    outcome = run(path, cache_dir=cache, out_dir=path.parent / "out", stages=["scene"])
    rec = {r.name: r for r in outcome.runs[0].records}["scene"].entry.result
    return float(rec["phase_at_ca_deg"])


def _scores(ev: dict, key: str, score: str) -> dict:
    return ((ev.get("scores") or {}).get(score) or {}).get(key) or {}


def run_case(texture: str, phase: float, min_phase: float, root: Path, cache: Path, frames: int) -> dict:
    """One texture at one phase: both meshes' scores, the check's decision and the refinement's time."""
    # phase at CA = acos(cos(theta) cos(min_phase)) for the B-plane angle theta from the sunny side
    ratio = math.cos(math.radians(phase)) / math.cos(math.radians(min_phase))
    theta = math.degrees(math.acos(max(-1.0, min(1.0, ratio))))
    changes = {**TEXTURES[texture], "encounter.side": "b_plane_angle", "encounter.b_plane_angle": f"{theta!r} deg"}
    path = _project(root / f"{texture}-{phase:g}", frames, changes)
    started, cpu = time.monotonic(), _cpu()
    outcome = run_batch(path, cache_dir=cache, out_dir=path.parent / "out")
    row = {"texture": texture, "phase_deg": phase, "b_plane_angle_deg": theta, "status": outcome.status,
           "wall_s": time.monotonic() - started, "cpu_s": _cpu() - cpu}
    if outcome.status != "ok":
        row["error"] = outcome.runs[0].error
        return row
    records = {r.name: r for r in outcome.runs[0].records}
    scene, rec, ev = (records[n].entry.result for n in ("scene", "reconstruct", "evaluate"))
    ref = rec.get("refine") or {}
    head = "bound" if ev.get("scored_model") == "bound" else "mission"
    stereo, refined = _scores(ev, "mesh", head), _scores(ev, "refined", head)
    s_shape, r_shape = _scores(ev, "mesh", "shape"), _scores(ev, "refined", "shape")
    accepted = bool(ref.get("accepted"))
    result = refined if accepted and refined else stereo
    row.update({"phase_at_ca_deg": scene.get("phase_at_ca_deg"), "chosen": rec.get("chosen"), "scored": head,
                "accepted": accepted, "note": ref.get("note"),
                "holdout_rms_stereo": ref.get("holdout_rms_stereo"), "holdout_rms_refined": ref.get("holdout_rms_refined"),
                "refine_s": ref.get("seconds"), "refine_cpu_s": ref.get("cpu_s"),
                "mesh_vertices": rec.get("mesh_vertices"), "observations": ref.get("observations"),
                "stereo_median_pct_R": stereo.get("accuracy_median_pct_R"),
                "refined_median_pct_R": refined.get("accuracy_median_pct_R"),
                "result_median_pct_R": result.get("accuracy_median_pct_R"),
                "stereo_completeness": stereo.get("completeness_observed"),
                "refined_completeness": refined.get("completeness_observed"),
                "result_completeness": result.get("completeness_observed"),
                "stereo_shape_median_pct_R": s_shape.get("accuracy_median_pct_R"),
                "refined_shape_median_pct_R": r_shape.get("accuracy_median_pct_R"),
                "stereo_shape_completeness": s_shape.get("completeness_observed"),
                "refined_shape_completeness": r_shape.get("completeness_observed")})
    return row


def _change(a, b):
    return None if a is None or b is None or a == 0 else b / a - 1.0


def goal(rows: list[dict]) -> dict:
    """The issue's goal over the measured rows: met or missed, with the measured gap.

    Judged on the **shape** score: the mission score's placement is the 1 km orbit-determination offset
    of the navigation knowledge (about 150 % R here, the same for both meshes), which no surface
    refinement changes; the mission numbers are in the rows and the summary beside it.
    """
    import statistics

    ok = [r for r in rows if r["status"] == "ok"]
    lo, hi = GOAL["phase_range_deg"]
    target = [r for r in ok if r["texture"] in LOW_TEXTURE and lo <= r["phase_deg"] <= hi]
    out = {"cases": len(target), "judged_on": "shape"}

    def med(values):
        values = [v for v in values if v is not None]
        return statistics.median(values) if values else None

    for r in ok:
        use_refined = r["accepted"] and r.get("refined_shape_median_pct_R") is not None
        r["result_shape_median_pct_R"] = r["refined_shape_median_pct_R"] if use_refined else r["stereo_shape_median_pct_R"]
        r["result_shape_completeness"] = r["refined_shape_completeness"] if use_refined else r["stereo_shape_completeness"]
    out["mission_median_change_refined"] = med([_change(r["stereo_median_pct_R"], r["refined_median_pct_R"])
                                                for r in target])
    out["shape_median_change_refined"] = med([_change(r["stereo_shape_median_pct_R"], r["refined_shape_median_pct_R"])
                                              for r in target])
    out["shape_median_change_result"] = med([_change(r["stereo_shape_median_pct_R"], r["result_shape_median_pct_R"])
                                             for r in target])
    comp = [r["result_shape_completeness"] for r in target if r.get("result_shape_completeness") is not None]
    out["result_completeness_min"] = min(comp) if comp else None
    comp = [r["refined_shape_completeness"] for r in target if r.get("refined_shape_completeness") is not None]
    out["refined_completeness_min"] = min(comp) if comp else None
    worst = [_change(r["stereo_shape_median_pct_R"], r["result_shape_median_pct_R"]) for r in ok]
    worst = [c for c in worst if c is not None]
    out["worst_result_change"] = max(worst) if worst else None
    worst = [_change(r["stereo_shape_median_pct_R"], r["refined_shape_median_pct_R"]) for r in ok]
    worst = [c for c in worst if c is not None]
    out["worst_refined_change"] = max(worst) if worst else None
    m = out["shape_median_change_result"]
    out["met"] = bool(m is not None and m <= -GOAL["median_error_drop"]
                      and (out["result_completeness_min"] or 0) >= GOAL["completeness_observed"]
                      and (out["worst_result_change"] or 0) <= GOAL["worst_case_increase"])
    return out


def table(rows: list[dict]) -> str:
    """The table as text: mission and shape median accuracy in % R; completeness: the shape score's observed
    completeness within tau = 1 % R (the mission score's is ~0: its placement is ~600 m off)."""
    head = (f"{'texture':>7} {'phase':>5} {'CA ph.':>6} {'stereo %R':>9} {'refined %R':>10} {'change':>7} "
            f"{'shape st.':>9} {'shape ref.':>10} {'compl. st.':>10} {'compl. ref.':>11} {'held-out st./ref.':>17} "
            f"{'kept':>5} {'refine s':>8} {'cpu s':>7} {'run s':>6}")
    lines = [head, "-" * len(head)]
    f = lambda v, fmt: "-" if v is None else fmt.format(v)  # noqa: E731
    for r in rows:
        if r["status"] != "ok":
            lines.append(f"{r['texture']:>7} {r['phase_deg']:>5g} failed: {r.get('error')}")
            continue
        ch = _change(r["stereo_median_pct_R"], r["refined_median_pct_R"])
        lines.append(
            f"{r['texture']:>7} {r['phase_deg']:>5g} {f(r['phase_at_ca_deg'], '{:6.1f}'):>6} "
            f"{f(r['stereo_median_pct_R'], '{:9.3f}'):>9} {f(r['refined_median_pct_R'], '{:10.3f}'):>10} "
            f"{f(None if ch is None else 100 * ch, '{:+6.1f}%'):>7} "
            f"{f(r['stereo_shape_median_pct_R'], '{:9.3f}'):>9} {f(r['refined_shape_median_pct_R'], '{:10.3f}'):>10} "
            f"{f(r['stereo_shape_completeness'], '{:10.3f}'):>10} {f(r['refined_shape_completeness'], '{:11.3f}'):>11} "
            f"{f(r['holdout_rms_stereo'], '{:.4f}') + ' / ' + f(r['holdout_rms_refined'], '{:.4f}'):>17} "
            f"{'yes' if r['accepted'] else 'no':>5} {f(r['refine_s'], '{:8.1f}'):>8} "
            f"{f(r['refine_cpu_s'], '{:7.1f}'):>7} {r['wall_s']:6.0f}")
    g = goal(rows)
    fmt = lambda v: "-" if v is None else f"{100 * v:+.1f} %"  # noqa: E731
    num = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
    lines.append(
        f"goal, judged on the shape score (low texture, phase 30-80 deg, {g['cases']} cases): median error "
        f"{fmt(g['shape_median_change_result'])} with the check's choice, {fmt(g['shape_median_change_refined'])} "
        f"refined alone (needed <= -30 %); observed completeness min {num(g['result_completeness_min'])} with the "
        f"check's choice, {num(g['refined_completeness_min'])} refined alone (needed >= 0.90); worst case "
        f"{fmt(g['worst_result_change'])} with the check's choice, {fmt(g['worst_refined_change'])} refined alone "
        f"(allowed <= +5 %): {'MET' if g['met'] else 'MISSED'}; mission median error refined alone "
        f"{fmt(g['mission_median_change_refined'])}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--phases", default="10,40,80,110")
    parser.add_argument("--textures", default="smooth,albedo,steins")
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--out", default=str(ROOT / "build" / "bench" / "photoclinometry.json"))
    parser.add_argument("--cache", default=str(ROOT / "build" / "bench" / "cache-photoclinometry"))
    parser.add_argument("--table", help="print the table of this JSON file and stop")
    args = parser.parse_args(argv)
    if args.table:
        print(table(json.loads(Path(args.table).read_text())["rows"]))
        return 0
    root = Path(args.out).parent / "photoclinometry-projects"
    cache = Path(args.cache)
    rows = []
    for texture in args.textures.split(","):
        min_phase = _min_phase(root / texture, cache, args.frames, TEXTURES[texture])
        for phase in (float(p) for p in args.phases.split(",")):
            rows.append(run_case(texture, phase, min_phase, root, cache, args.frames))
            atomic_write_text(args.out, json.dumps({"goal": GOAL, "rows": rows, "summary": goal(rows)}, indent=1))
            print(table(rows), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
