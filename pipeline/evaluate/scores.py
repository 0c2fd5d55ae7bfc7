"""The three scores of a reconstruction: *mission*, *shape* and *bound*.

* **mission** — the model placed in the body frame by what a mission knows: a similarity from the
  reconstruction's own cameras to the known camera poses (:func:`mission_placement`; the ``[navigation]``
  knowledge when the project has it, else the simulated poses), or as it is for a model the navigation
  mapper built from that knowledge in the body frame. No fit to the truth: the headline number.
* **shape** — the mission-placed model moved by a rigid (never scaled) fit to the truth
  (:func:`shape_fit`, trimmed ICP): the error of the shape alone. The fit's shift and rotation are part
  of the score: a fit that moves the model 57 m has hidden 57 m of placement error.
* **bound** — the triangulation from the exact simulated poses, in the body frame as it is: an upper
  bound no mission reaches (:data:`BOUND_LABEL`).

:func:`measure` turns a placed model (points, or a mesh) into the metrics of
:func:`pipeline.evaluate.metrics.scores`; :func:`choice` says how the scored model was chosen.
"""

from __future__ import annotations

import numpy as np

from . import align, metrics

MISSION, SHAPE, BOUND = "mission", "shape", "bound"
SCORES = (MISSION, SHAPE, BOUND)
BOUND_LABEL = "upper bound: exact simulated poses, not available to a mission"
DESCRIPTIONS = {
    MISSION: "placed by its own cameras against what the mission knows of them; no fit to the truth",
    SHAPE: "after a rigid (never scaled) fit to the truth: the shape error alone",
    BOUND: BOUND_LABEL,
}


def mission_placement(R_model: np.ndarray, centres_model: np.ndarray, R_known: np.ndarray,
                      c_known: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity (s, A, T) model -> body from the model's cameras and the known poses of the same frames.

    The known poses are what the mission has (navigation knowledge); the truth is never looked at.
    """
    return align.from_cameras(R_model, centres_model, R_known, c_known)


def _median_distance(points: np.ndarray, truth, radius: float) -> float:
    # beyond 0.1 R a distance may be one truth edge long: enough to rank starting points that far off
    return float(np.median(truth.query(points, exact_below=0.1 * radius)[0]))


def shape_fit(points: np.ndarray, truth, radius: float, starts: dict | None = None, seed: int = 0,
              iterations: int = 100) -> tuple[np.ndarray, np.ndarray, dict]:
    """Rigid motion (dR, dt) of already placed points onto the truth: x_shape = dR x + dt.

    Parameters
    ----------
    points : ndarray (n, 3)
        The model after its mission placement [m], body frame.
    truth : MeshDistance
        The truth surface.
    starts : dict, optional
        Name -> (dR, dt) starting motions besides ``"mission"`` (the identity), e.g. from tracks shared
        with the exact-pose triangulation; the one with the lowest median distance starts the ICP.

    Returns
    -------
    dR, dt, info
        ``info``: ``shift_m`` (how far the fit moved the model's centroid), ``rotation_deg``, the start
        used and the ICP's iterations and rms.
    """
    options = {"mission": (np.eye(3), np.zeros(3)), **(starts or {})}
    medians = {name: _median_distance(points @ R.T + t, truth, radius) for name, (R, t) in options.items()}
    start = min(medians, key=medians.get)
    R0, t0 = options[start]
    _, dR, dt, icp = align.icp(points, truth, 1.0, R0, t0, iterations=iterations, seed=seed,
                               exact_below=0.05 * radius)
    centre = points.mean(axis=0)
    info = {"shift_m": float(np.linalg.norm(dR @ centre + dt - centre)),
            "rotation_deg": float(np.degrees(align.rotation_angle(dR))),
            "translation_m": np.asarray(dt).tolist(), "rotation": np.asarray(dR).tolist(),
            "start": start, "median_m_by_start": medians, **icp}
    return dR, dt, info


def start_from_similarity(mission: tuple, other: tuple, points_model: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rigid motion from the mission placement to another similarity's rotation, keeping the mission's
    scale: the model's centroid goes where ``other`` puts it (a starting point of :func:`shape_fit`)."""
    s_m, A_m, T_m = mission
    s_o, A_o, T_o = other
    dR = A_o @ A_m.T
    c = points_model.mean(axis=0)
    target = s_o * A_o @ c + T_o
    return dR, target - dR @ (s_m * A_m @ c + T_m)


def measure(verts: np.ndarray, faces: np.ndarray | None, truth, samples: np.ndarray, observed: np.ndarray,
            radius: float, tau: float, sample_points: int, seed: int) -> tuple[dict, np.ndarray]:
    """Metrics of a placed model (points when ``faces`` is None, else a mesh sampled area-uniformly).

    Returns the metrics and the signed reconstruction -> truth distances [m] (positive outside).
    """
    from .distance import MeshDistance

    if faces is None:
        signed = truth.signed(verts, exact_below=0.1 * radius)
        comp = metrics.nearest_point_distance(samples, verts)
    else:
        rs, _ = metrics.sample_surface(verts, faces, sample_points, seed)
        signed = truth.signed(rs, exact_below=0.1 * radius)
        recon = MeshDistance(verts, faces)
        comp = np.empty(len(samples))  # exact where observed; elsewhere only "beyond tau" must be right
        comp[observed] = recon.query(samples[observed], exact_below=0.1 * radius)[0]
        comp[~observed] = recon.query(samples[~observed], exact_below=2.0 * tau)[0]
    return metrics.scores(np.abs(signed), signed, comp, observed, radius, tau), signed


def rejection(cand: dict, mirrored: bool) -> str | None:
    """Why a reconstruct candidate (its JSON) was not usable, or None when it was."""
    if cand.get("status") != "ok":
        return f"failed ({cand.get('note') or 'no model'})"
    corr = (cand.get("extra") or {}).get("shading_correlation")
    if corr is not None and corr < 0.0:
        return "mirror image (shading against the Sun)"
    if mirrored:
        return "mirror image (tracks against the exact-pose triangulation)"
    return None


def choice(candidates: list[dict], chosen: str, reference: str | None, mirrored: dict[str, bool]) -> dict:
    """How the scored model was chosen, for the report's first lines and ``summary.json``.

    Parameters
    ----------
    candidates : list of dict
        The reconstruct stage's candidates (``name``, ``kind``, ``status``, ``note``, ``extra``, ``folder``).
    chosen : str
        The candidate the reconstruct stage chose (by observable quality, never the truth).
    reference : str or None
        The folder of the exact-pose triangulation (a candidate's folder when one has exact poses).
    mirrored : dict
        Candidate name -> flagged as a mirror image by the evaluation.

    Returns
    -------
    dict
        ``scored_model``: ``"mission"`` (a model a mission could have), ``"bound"`` (the exact simulated
        poses) or ``"reference"`` (known poses with simulated errors); ``how``: one sentence;
        ``rejected``: name -> reason; ``mirrored``: whether the scored model is flagged as a mirror image.
    """
    by_name = {c["name"]: c for c in candidates}
    cand = by_name[chosen]
    rejected = {c["name"]: r for c in candidates if c.get("kind") != "reference"
                and (r := rejection(c, mirrored.get(c["name"], False))) is not None}
    mission = [c["name"] for c in candidates if c.get("kind") != "reference"]
    why = "; ".join(f"{name}: {reason}" for name, reason in rejected.items())
    if cand.get("kind") == "reference":
        exact = reference is not None and cand.get("folder") == reference
        scored = BOUND if exact else "reference"
        what = "the exact simulated poses" if exact else "the simulated poses with simulated errors"
        if mission:
            reasons = sorted({r.split(" (")[0] for r in rejected.values()})
            how = (f"fallback: every SfM model was rejected ({', '.join(reasons)}: {why}); the scores are those "
                   f"of {chosen}, {what}")
        else:
            how = f"the only mapper is {chosen}: the scores are those of {what}"
        if exact:
            how += f" ({BOUND_LABEL})"
    else:
        scored = MISSION
        how = f"chosen by observable quality (registered frames, points, reprojection error) among {', '.join(mission)}"
        if rejected:
            how += f"; rejected: {why}"
        if mirrored.get(chosen):
            how += f"; {chosen} itself is flagged as a mirror image: its scores are those of a wrong shape"
    return {"scored_model": scored, "how": how, "rejected": rejected, "mirrored": bool(mirrored.get(chosen, False))}
