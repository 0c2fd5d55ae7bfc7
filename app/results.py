"""Reading stage results from the cache for the result tabs (no Qt).

The tabs look up each stage's entry by the key the current project gives it
(:func:`pipeline.staleness.stage_states`), so they always show the results of
the parameters on screen, and "not run yet" when that key has no entry.
"""

from __future__ import annotations

import numpy as np

STRETCHES = ("linear", "log", "asinh")


def item_entry(cache, entry, item: str):
    """The cache entry of one item (e.g. ``"f0007"``) of a stage entry, or None (not run, or gone)."""
    if entry is None or item not in entry.item_names():
        return None
    try:
        return entry.item(item)
    except FileNotFoundError:  # removed from the cache since the key was looked up: show "missing"
        return None


def frame_item(k: int) -> str:
    """Item id of frame ``k``."""
    return f"f{k:04d}"


def read_png(path) -> np.ndarray | None:
    """A PNG as an array (8/16 bit kept), or None when absent."""
    import cv2

    if not path.is_file():
        return None
    return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)


def frame_image(cache, states: dict, kind: str, k: int, instrument) -> tuple[np.ndarray | None, str]:
    """One frame of a stage for display: ``kind`` is 'raw', 'composed' or 'compressed'.

    Returns the image (float radiance per unit irradiance for raw, ADU otherwise) and
    its unit, or ``(None, reason)``.
    """
    stage = {"raw": "render", "composed": "compose", "compressed": "compress"}[kind]
    state = states.get(stage)
    if state is None or state.entry is None:
        return None, f"{stage} not run yet for these parameters"
    entry = item_entry(cache, state.entry, frame_item(k))
    if entry is None:
        return None, f"{stage}: frame {k} missing"
    if kind == "raw":
        from pipeline.stages.render import rendered_frame

        return rendered_frame(entry, instrument)[0], "radiance / irradiance [1/sr]"
    from pipeline.stages.compose import SCIENCE
    from pipeline.stages.compress import DECODED

    image = read_png(entry.file(SCIENCE if kind == "composed" else DECODED))
    if image is None:
        return None, f"{stage}: frame {k} has no image (lost on the link?)"
    return image, "ADU"


def stretch(image: np.ndarray, how: str, lo: float | None = None, hi: float | None = None) -> np.ndarray:
    """Display stretch to 0..1: 'linear', 'log' (log1p of 1000 x) or 'asinh' (soft 2 % of the peak)."""
    x = image.astype(np.float64)
    lo = float(np.min(x)) if lo is None else lo
    hi = float(np.max(x)) if hi is None else hi
    span = hi - lo if hi > lo else 1.0
    x = np.clip((x - lo) / span, 0.0, 1.0)
    if how == "log":
        return np.log1p(1000.0 * x) / np.log1p(1000.0)
    if how == "asinh":
        return np.arcsinh(x / 0.02) / np.arcsinh(1.0 / 0.02)
    return x


def settings(model) -> list[tuple[str, float | None]]:
    """Codec settings of a project: the one sent first, then the rate-distortion ones."""
    from pipeline.stages.compress import codec_settings

    return codec_settings(model.compression)


def difference(cache, states: dict, k: int, setting: tuple[str, float | None] | None = None):
    """Signed difference decoded - composed of frame ``k`` (int64) on the pixels that were sent.

    ``setting`` None: the frame as received (the stage's ``decoded.png``); otherwise that codec setting
    is applied to the composed frame here (as the stage measured it). Returns ``(diff, label)`` or None.
    See :mod:`app.compression_results`, which also gives the original and decoded pixels.
    """
    from .compression_results import difference as _difference

    return _difference(cache, states, k, setting)


def per_frame_metrics(cache, entry) -> list[dict]:
    """The metrics of every compressed frame (item results), sorted by frame."""
    rows = []
    for item in entry.item_names():
        e = item_entry(cache, entry, item)
        if e is not None:
            rows.append({"frame": item, **{k: v for k, v in e.result.items() if not isinstance(v, (list, dict))}})
    return rows


def flat_numbers(result: dict, prefix: str = "") -> dict[str, float]:
    """Numeric leaves of a nested result mapping as ``{"a.b": value}`` (lists left out)."""
    out: dict[str, float] = {}
    for key, value in (result or {}).items():
        if isinstance(value, bool):
            continue
        if isinstance(value, (int, float)):
            out[prefix + key] = float(value)
        elif isinstance(value, dict):
            out.update(flat_numbers(value, f"{prefix}{key}."))
    return out


def format_axis(value):
    """A study axis value for a table cell: numbers stay numbers, quantities and tables become text."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return value
    if isinstance(value, dict):
        return ", ".join(f"{k}={v}" for k, v in value.items())
    return str(value)


def largest_error(cache, entry) -> int:
    """Largest |error| [ADU] over every frame and codec setting of a compress entry (the fixed scale)."""
    worst = int(entry.result.get("max_abs_error") or 0)
    for item in entry.item_names():
        e = item_entry(cache, entry, item)
        if e is not None:
            worst = max([worst] + [int(p.get("max_abs_error", 0)) for p in e.result.get("rd", [])])
    return worst


def overlay_frame(ctx, k: int, preview=None) -> tuple[np.ndarray, str] | None:
    """The frame laid over the 3D camera view: ``(image, label)`` or None.

    The render stage's frame ``k`` (Cycles, or the engine the project names) when the render stage has it for the parameters on screen
    (radiance, asinh-stretched so that a dim limb still shows its outline), else the quick-look
    preview when it shows frame ``k``.
    """
    if ctx is not None and ctx.project is not None and ctx.states:
        state = ctx.states.get("render")
        entry = item_entry(ctx.cache, state.entry, frame_item(k)) if state is not None else None
        if entry is not None:
            from pipeline.render.images import asinh_stretch
            from pipeline.stages.render import rendered_frame

            radiance = rendered_frame(entry, ctx.project.model.instrument)[0]
            return asinh_stretch(radiance), f"rendered frame {k} ({ctx.project.model.render.engine})"
    if preview is not None and getattr(preview, "shown_frame", -1) == k and preview.last_image is not None:
        return preview.last_image, f"quick-look of frame {k}"
    return None


# --- Reconstruction tab -------------------------------------------------------------------------------

def reconstruction_models(rec_result: dict, ev_result: dict | None, cfg) -> list[dict]:
    """The reconstructed candidates the tab can show, the chosen one first.

    Each: ``name``, ``kind`` (sfm / navigation / reference), ``chosen``, ``rejected`` (reason or ''),
    ``exact`` (its cameras are the simulated poses, not estimated), ``folder`` and ``label`` (for the
    model switcher). Only candidates that produced a model (status ok) are listed.
    """
    from pipeline.reconstruct.mappers import MAPPERS

    chosen = rec_result.get("chosen")
    rejected = ((ev_result or {}).get("choice") or {}).get("rejected") or {}
    out = []
    for cand in rec_result.get("candidates", []):
        if cand.get("status") != "ok":
            continue
        name = cand["name"]
        try:
            exact = bool(MAPPERS.get(name).exact_poses(cfg))
        except KeyError:  # a mapper of another version: say nothing it cannot know
            exact = False
        state = "chosen" if name == chosen else (f"rejected: {rejected[name]}" if name in rejected else "candidate")
        label = f"{name} ({cand.get('kind', 'sfm')}, {state}; {cand.get('registered', 0)} cameras, " \
                f"{cand.get('points', 0)} points)"
        out.append({"name": name, "kind": cand.get("kind", "sfm"), "chosen": name == chosen,
                    "rejected": rejected.get(name, ""), "exact": exact, "folder": cand.get("folder", ""),
                    "label": label})
    out.sort(key=lambda m: not m["chosen"])
    return out


def model_caption(model: dict, rec_result: dict, ev_result: dict | None, cfg) -> str:
    """One line saying what the tab shows: model, its score, mapper kind, dense method and mesher."""
    scored = (ev_result or {}).get("scored_model")
    if model["chosen"]:
        what = f"the chosen model <b>{model['name']}</b>"
        if scored:
            what += f", scored as <b>{scored}</b>"
    else:
        what = f"candidate <b>{model['name']}</b> (not the chosen one"
        what += f": rejected, {model['rejected']})" if model["rejected"] else ")"
    poses = {"reference": "exact simulated poses, not estimated" if model["exact"] else "perturbed simulated poses",
             "navigation": "poses from the navigation knowledge, refined by bundle adjustment",
             "sfm": "poses estimated by SfM"}.get(model["kind"], model["kind"])
    surface = (f"dense: {cfg.dense}, mesh: {cfg.mesh} of the chosen model" if model["chosen"]
               else "sparse points only (dense stereo and the mesh are made for the chosen model)")
    return f"Showing {what}; mapper kind {model['kind']} ({poses}); {surface}."


def placed_model(rec_entry, ev_result: dict | None, model: dict) -> dict | None:
    """A candidate's points and cameras in the body frame by its mission placement, beside the true cameras.

    Returns ``points`` (m, 3), ``centres`` (n, 3) reconstructed, ``true_centres`` (n, 3), ``frames`` (n,),
    ``placement`` (text) and ``per_frame`` camera errors (from evaluate), or None without the files.
    """
    from pipeline.evaluate.align import apply
    from pipeline.stages.reconstruct import MODEL

    path = rec_entry.file(model["folder"]) / MODEL if model["folder"] else None
    scored = ((ev_result or {}).get("candidates") or {}).get(model["name"])
    if path is None or not path.is_file() or scored is None:
        return None
    arrays = np.load(path)
    al = scored["alignment"]
    s, A, T = float(al["scale"]), np.asarray(al["rotation"], float), np.asarray(al["translation_m"], float)
    return {"points": apply(s, A, T, arrays["points"]), "centres": apply(s, A, T, arrays["centres"]),
            "frames": np.asarray(arrays["frames"]), "names": [str(n) for n in arrays["names"]],
            "placement": al.get("placement", ""), "per_frame": (scored.get("cameras") or {}).get("per_frame") or []}


def frame_matches(rec_entry, rec_result: dict, model: dict) -> list[dict]:
    """Per frame: SIFT keypoints, whether the model registered it, and its observations of 3D points
    (the matches that survived geometric verification and triangulation: the model's inliers)."""
    import pycolmap

    keypoints = rec_result.get("keypoints") or {}
    folder = rec_entry.file(model["folder"]) if model["folder"] else None
    seen: dict[str, tuple[int, int]] = {}
    if folder is not None and (folder / "images.bin").is_file():
        rec = pycolmap.Reconstruction(str(folder))
        for image in rec.images.values():
            stem = image.name.rsplit(".", 1)[0]
            seen[stem] = (int(image.num_points3D), int(len(image.points2D)))
    rows = []
    for name in sorted(set(keypoints) | set(seen)):
        obs, pts2d = seen.get(name, (0, 0))
        rows.append({"frame": name, "keypoints": int(keypoints.get(name, pts2d)), "registered": name in seen,
                     "observations": obs})
    return rows


def pair_matches(rec_entry, model: dict, a: str, b: str) -> tuple[np.ndarray, np.ndarray]:
    """Pixel positions (k, 2) in frames ``a`` and ``b`` of the 3D points both observe (the model's tracks).

    The COLMAP database is not kept with the results, so these are the verified, triangulated matches.
    """
    import pycolmap

    rec = pycolmap.Reconstruction(str(rec_entry.file(model["folder"])))
    by_name = {img.name.rsplit(".", 1)[0]: img for img in rec.images.values()}
    if a not in by_name or b not in by_name:
        return np.zeros((0, 2)), np.zeros((0, 2))

    def observed(image) -> dict[int, np.ndarray]:
        return {int(p.point3D_id): np.asarray(p.xy, float) for p in image.points2D if p.has_point3D()}

    pa, pb = observed(by_name[a]), observed(by_name[b])
    shared = sorted(set(pa) & set(pb))
    return (np.array([pa[i] for i in shared]).reshape(-1, 2), np.array([pb[i] for i in shared]).reshape(-1, 2))
