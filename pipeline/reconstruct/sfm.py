"""Sparse reconstruction with pycolmap: features, matching, the mapper candidates and their choice.

The mappers (``reconstruction.mappers``) are backends in :mod:`pipeline.reconstruct.mappers`, each of a
kind: ``sfm`` (images alone: ``incremental``, ``global``, ``prior`` with position priors), ``navigation``
(helped by the mission's navigation knowledge) or ``reference`` (``known_poses``: triangulation with the
simulated poses, the upper bound that separates "SfM failed" from "the images carry no information").

The chosen candidate is picked by observable quality only, never by the truth: first whether its
shading agrees with the Sun (:func:`shading_consistency`; a depth-reversed "mirror" model, the
weak-perspective ambiguity of a narrow field of view, has its surface normals reflected and its shading
anti-correlated with the Sun direction), then registered frames, 3D points and mean reprojection error;
a ``reference`` candidate is chosen only when no other is usable (failed, or depth-reversed by the
shading test). All candidates are written and reported.

Narrow-angle cameras (focal length / image size > 10, common for fly-by imagers) are flagged as bogus
by COLMAP's default checks, which silently drops every triangulation; the limits are raised here.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .frames import Intrinsics, frame_index

log = logging.getLogger("sispo.reconstruct")

FOCAL_RATIO_LIMIT = 1e5  # COLMAP's default of 10 rejects narrow-angle cameras


@dataclass
class Candidate:
    """One mapper's result (JSON-native via :meth:`to_json`)."""

    name: str
    status: str = "failed"
    note: str = ""
    frame: str = "arbitrary"  # "arbitrary" (similarity-free) or "body" (metric, body-fixed)
    kind: str = "sfm"  # the mapper's kind: "sfm", "navigation" or "reference"
    priors: bool = False  # whether the mapper used camera-position priors
    registered: int = 0
    points: int = 0
    reprojection_px: float | None = None
    track_length: float | None = None
    models: int = 0
    seconds: float = 0.0
    folder: str = ""  # relative to the stage folder
    extra: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """Plain dict for the stage result."""
        return asdict(self)

    def quality_key(self) -> tuple:
        """Observable quality, larger is better (never uses the truth)."""
        err = self.reprojection_px if self.reprojection_px is not None else float("inf")
        return (self.status == "ok", not reversed_by_shading(self), self.registered, self.points, -err)


@contextlib.contextmanager
def colmap_cancellation(token):
    """A pycolmap CancellationToken that follows our cooperative :class:`~pipeline.jobs.CancelToken`."""
    import pycolmap

    colmap_token = pycolmap.CancellationToken()
    done = threading.Event()

    def _watch():
        while not done.wait(0.2):
            if token.cancelled:
                colmap_token.cancel()
                return

    watcher = threading.Thread(target=_watch, daemon=True)
    watcher.start()
    try:
        yield colmap_token
    finally:
        done.set()
        watcher.join()


def write_pose_priors(db_path: Path, positions: dict[str, np.ndarray], sigma_m: float) -> int:
    """Store camera-position priors (body-fixed frame, metres) for the images in the database."""
    import pycolmap

    db = pycolmap.Database.open(db_path)
    try:
        db.clear_pose_priors()
        count = 0
        for image in db.read_all_images():
            pos = positions.get(Path(image.name).stem)
            if pos is None:
                continue
            prior = pycolmap.PosePrior(
                corr_data_id=pycolmap.data_t(pycolmap.sensor_t(pycolmap.SensorType.CAMERA, image.camera_id),
                                             image.image_id),
                position=np.asarray(pos, float), position_covariance=np.eye(3) * sigma_m ** 2,
                coordinate_system=pycolmap.PosePriorCoordinateSystem.CARTESIAN)
            db.write_pose_prior(prior)
            count += 1
        return count
    finally:
        db.close()


def extract_cropped(images: Path, crops: Path, offsets: dict[str, tuple[int, int]], db_path: Path,
                    reader, extraction, token) -> None:
    """SIFT on the cropped frames, written to ``db_path`` as features of the full frames.

    The full frames are imported with the instrument's camera; each crop's keypoints are shifted by
    its box's corner (COLMAP's keypoint x, y are the first two columns), descriptors copied as they are.
    """
    import pycolmap

    crop_db = db_path.with_name("crops.db")
    crop_db.unlink(missing_ok=True)
    with colmap_cancellation(token) as ct:
        pycolmap.extract_features(crop_db, crops, camera_mode=pycolmap.CameraMode.PER_IMAGE,
                                  extraction_options=extraction, device=pycolmap.Device.cpu, cancellation_token=ct)
    token.check()
    pycolmap.Database.open(db_path).close()  # import_images needs an existing database
    pycolmap.import_images(db_path, images, camera_mode=pycolmap.CameraMode.SINGLE, options=reader)
    src, dst = pycolmap.Database.open(crop_db), pycolmap.Database.open(db_path)
    try:
        ids = {im.name: im.image_id for im in src.read_all_images()}
        for image in dst.read_all_images():
            sid = ids.get(image.name)
            if sid is None:
                continue
            keypoints = np.array(src.read_keypoints(sid), np.float32, copy=True)
            x0, y0 = offsets[Path(image.name).stem]
            if len(keypoints):
                keypoints[:, 0] += x0
                keypoints[:, 1] += y0
            dst.write_keypoints(image.image_id, keypoints)
            dst.write_descriptors(image.image_id, src.read_descriptors(sid))
    finally:
        src.close()
        dst.close()
    crop_db.unlink(missing_ok=True)


def build_database(images: Path, db_path: Path, intr: Intrinsics, cfg, token, *,
                   priors: dict[str, np.ndarray] | None = None, threads: int = -1,
                   crops: tuple[Path, dict[str, tuple[int, int]]] | None = None) -> dict:
    """Extract SIFT features and match them into ``db_path``; returns counts per step.

    ``cfg`` is the project's reconstruction section. Spatial matching needs ``priors``.
    """
    import pycolmap

    reader = pycolmap.ImageReaderOptions(camera_model=intr.model, camera_params=intr.colmap_params())
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = threads
    extraction.sift.max_num_features = cfg.max_features
    extraction.sift.peak_threshold = cfg.peak_threshold
    timings = {}
    started = time.monotonic()
    if crops is not None:
        extract_cropped(images, crops[0], crops[1], db_path, reader, extraction, token)
    else:
        with colmap_cancellation(token) as ct:
            pycolmap.extract_features(db_path, images, camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                                      extraction_options=extraction, device=pycolmap.Device.cpu, cancellation_token=ct)
    token.check()
    timings["features_s"] = time.monotonic() - started
    if priors:
        write_pose_priors(db_path, priors, cfg.prior_sigma)
    verification = pycolmap.TwoViewGeometryOptions()
    # A small body far away is nearly planar in depth: do not let a homography veto the essential matrix.
    verification.max_H_inlier_ratio = 1.0
    verification.ransac.random_seed = cfg.seed  # -1 would seed from the clock: runs would differ
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = threads
    started = time.monotonic()
    with colmap_cancellation(token) as ct:
        if cfg.matcher == "exhaustive":
            pycolmap.match_exhaustive(db_path, matching_options=matching, verification_options=verification,
                                      device=pycolmap.Device.cpu, cancellation_token=ct)
        elif cfg.matcher == "spatial":
            if not priors:
                raise ValueError("spatial matching needs camera-position priors")
            pairing = pycolmap.SpatialPairingOptions(ignore_z=False, max_num_neighbors=max(2 * cfg.overlap, 2),
                                                     max_distance=float("inf"))
            pycolmap.match_spatial(db_path, matching_options=matching, pairing_options=pairing,
                                   verification_options=verification, device=pycolmap.Device.cpu, cancellation_token=ct)
        else:
            pairing = pycolmap.SequentialPairingOptions(overlap=cfg.overlap, quadratic_overlap=cfg.quadratic_overlap)
            pycolmap.match_sequential(db_path, matching_options=matching, pairing_options=pairing,
                                      verification_options=verification, device=pycolmap.Device.cpu,
                                      cancellation_token=ct)
    token.check()
    timings["matching_s"] = time.monotonic() - started
    return {**timings, **database_counts(db_path)}


def database_counts(db_path: Path) -> dict:
    """Keypoints per frame and verified pairs in a COLMAP database."""
    import pycolmap

    db = pycolmap.Database.open(db_path)
    try:
        keypoints = {Path(im.name).stem: int(db.num_keypoints_for_image(im.image_id)) for im in db.read_all_images()}
        return {"keypoints": dict(sorted(keypoints.items())), "matched_pairs": int(db.num_matched_image_pairs()),
                "verified_pairs": int(db.num_verified_image_pairs())}
    finally:
        db.close()


def refine_distortion(cfg) -> bool:
    """Whether bundle adjustment refines the distortion coefficients (``reconstruction.intrinsics =
    'estimate'``); focal length and principal point stay fixed either way."""
    return cfg.intrinsics == "estimate"


def incremental_options(seed: int, use_priors: bool = False, refine_distortion: bool = False):
    """Incremental mapper options; one thread, so a run is reproducible (multi-threaded bundle
    adjustment gave 169 vs 172 points and a different choice on two runs of the same inputs).
    ``refine_distortion``: the camera's extra (distortion) parameters are refined by bundle adjustment."""
    import pycolmap

    opts = pycolmap.IncrementalPipelineOptions()
    opts.random_seed = opts.mapper.random_seed = opts.triangulation.random_seed = seed
    opts.num_threads = opts.mapper.num_threads = 1
    opts.ba_refine_focal_length = False
    opts.ba_refine_principal_point = False
    opts.ba_refine_extra_params = refine_distortion
    opts.mapper.abs_pose_refine_focal_length = False
    opts.mapper.abs_pose_refine_extra_params = refine_distortion
    opts.max_focal_length_ratio = opts.mapper.max_focal_length_ratio = FOCAL_RATIO_LIMIT
    opts.triangulation.max_focal_length_ratio = FOCAL_RATIO_LIMIT
    opts.mapper.init_min_num_inliers = 30
    opts.mapper.init_min_tri_angle = 4.0
    opts.mapper.abs_pose_min_num_inliers = 15
    opts.min_model_size = 3
    opts.use_prior_position = use_priors
    opts.use_robust_loss_on_prior_position = use_priors
    return opts


def global_options(seed: int, refine_distortion: bool = False):
    import pycolmap

    opts = pycolmap.GlobalPipelineOptions()
    opts.random_seed = opts.mapper.random_seed = seed
    opts.num_threads = opts.mapper.num_threads = 1  # reproducible runs (see incremental_options)
    opts.min_model_size = 3
    ba = opts.mapper.bundle_adjustment
    ba.refine_focal_length = False
    ba.refine_principal_point = False
    ba.refine_extra_params = refine_distortion
    opts.mapper.retriangulation.max_focal_length_ratio = FOCAL_RATIO_LIMIT
    opts.mapper.global_positioning.use_gpu = False
    ba.ceres.use_gpu = False
    return opts


def perturbed_poses(R_cam_from_body: np.ndarray, cam_pos_body_m: np.ndarray, position_sigma_m: float,
                    angle_sigma_rad: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Simulated poses with Gaussian position and attitude errors (a navigation-knowledge error model).

    Returns rotations (n, 3, 3) body -> camera and camera centres (n, 3) in metres; zero sigmas give
    the poses unchanged.
    """
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    n = len(cam_pos_body_m)
    rot = Rotation.from_rotvec(rng.normal(0.0, 1.0, (n, 3)) * angle_sigma_rad).as_matrix() @ R_cam_from_body
    pos = cam_pos_body_m + rng.normal(0.0, 1.0, (n, 3)) * position_sigma_m
    return rot, pos


def known_pose_model(db_path: Path, images: Path, out: Path, rotations: np.ndarray, centres: np.ndarray,
                     seed: int, token, camera_params=None):
    """Triangulate the database's matches with given poses (rotations body->camera, centres in m);
    ``camera_params`` replace the database camera's parameters (a refined distortion)."""
    import pycolmap

    db = pycolmap.Database.open(db_path)
    try:
        rec = pycolmap.Reconstruction()
        for camera in db.read_all_cameras():
            if camera_params is not None:
                camera.params = np.asarray(camera_params, np.float64)
            rec.add_camera_with_trivial_rig(camera)
        for image in db.read_all_images():
            k = frame_index(image.name)
            R, c = rotations[k], centres[k]
            pose = pycolmap.Rigid3d(np.hstack([R, (-R @ c)[:, None]]))
            keypoints = db.read_keypoints(image.image_id)[:, :2].astype(np.float64)
            rec.add_image_with_trivial_frame(pycolmap.Image(name=image.name, keypoints=keypoints,
                                                            camera_id=image.camera_id, image_id=image.image_id), pose)
    finally:
        db.close()
    out.mkdir(parents=True, exist_ok=True)
    with colmap_cancellation(token) as ct:
        return pycolmap.triangulate_points(rec, db_path, images, out, clear_points=True,
                                           options=incremental_options(seed), refine_intrinsics=False,
                                           cancellation_token=ct)


def run_mapper(mapper, db_path: Path, images: Path, work: Path, cfg, scene: dict,
               token) -> tuple[Candidate, object]:
    """Run one mapper (:class:`pipeline.reconstruct.mappers.Mapper`); returns its candidate record and
    the largest model (or None)."""
    import pycolmap

    pycolmap.set_random_seed(cfg.seed)
    cand = Candidate(mapper.name, frame=mapper.frame, kind=mapper.kind, priors=mapper.needs_priors)
    started = time.monotonic()
    out = work / f"mapper_{mapper.name}"
    out.mkdir(parents=True, exist_ok=True)
    best = None
    try:
        models = mapper.models(db_path, images, out, cfg, scene, token)
        token.check()
        models = {k: m for k, m in (models or {}).items() if m.num_reg_images() > 0}
        cand.models = len(models)
        if models:
            best = max(models.values(), key=lambda m: (m.num_reg_images(), m.num_points3D()))
    except Exception as exc:  # pycolmap raises plain RuntimeErrors; the candidate records why
        if token.cancelled:
            raise
        cand.note = f"{type(exc).__name__}: {exc}"
        best = None
    cand.seconds = time.monotonic() - started
    if best is None or best.num_points3D() == 0:
        cand.note = cand.note or "no model: no initial pair or no triangulated points"
        return cand, None
    cand.status = "ok"
    cand.registered, cand.points = int(best.num_reg_images()), int(best.num_points3D())
    cand.reprojection_px = float(best.compute_mean_reprojection_error())
    cand.track_length = float(best.compute_mean_track_length())
    if cand.models > 1:
        cand.note = f"{cand.models} separate models; the largest is kept"
    cand.extra.update(mapper.diagnostics(best, cfg, scene))
    cand.extra["shading_correlation"] = shading_consistency(best, images, scene)
    if reversed_by_shading(cand):
        cand.note = (cand.note + "; " if cand.note else "") + \
            "shading disagrees with the Sun: likely depth-reversed (mirror) model"
    return cand, best


def shading_consistency(rec, images: Path, scene: dict, min_samples: int = 50) -> float | None:
    """Rank correlation between observed brightness and the cosine of incidence predicted by the model.

    Uses only what a mission has: the model's points and camera rotations, the frames, and the Sun
    direction in each camera frame from the attitude (``R_cam_from_icrf``, the star tracker's knowledge)
    and the ephemeris (``sun_dir``). Normals are PCA normals of the sparse points. A correct model gives a
    positive correlation (measured +0.16 to +0.66), a depth-reversed one a negative one (-0.49). None
    with fewer than ``min_samples`` observations.
    """
    import cv2
    from scipy.stats import spearmanr

    from .surface import oriented_normals

    ids = list(rec.points3D.keys())
    if len(ids) < 12:
        return None
    xyz = np.array([rec.points3D[i].xyz for i in ids])
    centres = {i: np.asarray(rec.image(i).projection_center()) for i in rec.reg_image_ids()}
    view = np.array([np.mean([centres[el.image_id] - x for el in rec.points3D[pid].track.elements], axis=0)
                     for pid, x in zip(ids, xyz)])
    normals = oriented_normals(xyz, view, k=12)
    frames, predicted, observed = {}, [], []
    for n, pid in zip(normals, ids):
        for el in rec.points3D[pid].track.elements:
            image = rec.image(el.image_id)
            k = frame_index(image.name)
            if image.name not in frames:
                frames[image.name] = cv2.imread(str(images / image.name), cv2.IMREAD_GRAYSCALE)
            pixels = frames[image.name]
            u, v = image.points2D[el.point2D_idx].xy
            sun = scene["R_cam_from_icrf"][k] @ scene["sun_dir"][k]
            predicted.append(float(image.cam_from_world().rotation.matrix() @ n @ sun))
            observed.append(float(pixels[min(int(v), pixels.shape[0] - 1), min(int(u), pixels.shape[1] - 1)]))
    if len(predicted) < min_samples:
        return None
    value = spearmanr(predicted, observed).correlation
    return None if not np.isfinite(value) else float(value)


def reversed_by_shading(cand: Candidate) -> bool:
    """True when the candidate's shading is anti-correlated with the Sun (a likely mirror model)."""
    value = cand.extra.get("shading_correlation")
    return value is not None and value < 0.0


def choose(candidates: list[Candidate]) -> Candidate | None:
    """The candidate with the best observable quality.

    Mission candidates (kinds ``sfm`` and ``navigation``) whose shading disagrees with the Sun count as
    failed; a ``reference`` candidate is chosen only when it is the sole mapper or no mission candidate is
    usable.
    """
    ok = [c for c in candidates if c.status == "ok"]
    mission = [c for c in ok if c.kind != "reference" and not reversed_by_shading(c)]
    reference = [c for c in ok if c.kind == "reference"]
    pool = mission or reference or ok
    return max(pool, key=Candidate.quality_key) if pool else None


def model_arrays(rec) -> dict[str, np.ndarray]:
    """Registered cameras and 3D points of a pycolmap model as plain arrays (model frame).

    Keys: ``names`` (image stems), ``frames`` (frame numbers), ``R`` (n, 3, 3) model -> camera,
    ``t`` (n, 3), ``centres`` (n, 3), ``points`` (m, 3), ``errors`` (m,) px, ``track`` (m,) lengths,
    ``view_dir`` (m, 3) unit mean direction from the point to its observing cameras.
    """
    ids = sorted(rec.reg_image_ids())
    names, R, t = [], [], []
    centre_of = {}
    for image_id in ids:
        image = rec.image(image_id)
        pose = image.cam_from_world()
        names.append(Path(image.name).stem)
        R.append(pose.rotation.matrix())
        t.append(np.asarray(pose.translation))
        centre_of[image_id] = np.asarray(image.projection_center())
    pts, errs, tracks, views = [], [], [], []
    for point in rec.points3D.values():
        xyz = np.asarray(point.xyz)
        obs = [centre_of[el.image_id] for el in point.track.elements if el.image_id in centre_of]
        direction = np.mean([(c - xyz) / max(np.linalg.norm(c - xyz), 1e-30) for c in obs], axis=0) if obs else np.zeros(3)
        pts.append(xyz)
        errs.append(point.error)
        tracks.append(point.track.length())
        views.append(direction / max(np.linalg.norm(direction), 1e-30))
    return {
        "names": np.array(names), "frames": np.array([int(n[1:]) for n in names], dtype=np.int64),
        "R": np.array(R).reshape(-1, 3, 3), "t": np.array(t).reshape(-1, 3),
        "centres": np.array([centre_of[i] for i in ids]).reshape(-1, 3),
        "points": np.array(pts).reshape(-1, 3), "errors": np.array(errs, float), "track": np.array(tracks, np.int64),
        "view_dir": np.array(views).reshape(-1, 3),
    }
