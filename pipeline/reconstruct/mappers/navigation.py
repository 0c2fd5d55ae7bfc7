"""Navigation-aided mapping (``navigation``): the mission's knowledge of its cameras, refined by the images.

What a fly-by knows of its cameras (``[navigation]``, :func:`pipeline.scene.navigation.knowledge`): the
attitude from star trackers (arcseconds, white per frame, plus an optional constant misalignment) and
the position from orbit determination (one offset for the whole fly-by, plus optional white per-frame
noise). The mapper

1. triangulates the database's verified matches with the *known* poses (metric, body-fixed: the
   knowledge fixes the frame, so there is no similarity to choose and no mirror image to fall into);
2. runs a bundle adjustment (Ceres through pycolmap and pyceres) whose reprojection terms (Cauchy loss,
   1 px) are joined by prior terms that say what the knowledge is worth:

   * per frame, the rotation prior ``(log(R_i R_known_i^T) - b) / attitude_sigma`` (camera axes), with
     ``b`` one shared misalignment of prior ``attitude_bias / sqrt(3)`` per axis when that is non-zero;
   * one orbit-determination offset ``d`` for the fly-by (a Normal prior with the along/cross-track
     covariance of the error model) and per frame the centre term
     ``(c_i + d - c_known_i) / position_noise`` (floored at 1 cm: the relative positions over a fly-by's
     minutes are what the dynamics know best);

3. triangulates again with the adjusted poses and adjusts once more.

What the images can and cannot tell: the relative attitudes and the attitude about every axis the
camera track constrains improve; a common shift of every camera *and* every point leaves each image
unchanged, so the offset ``d`` stays at its prior (the model's position in the body frame is as good as
orbit determination). :meth:`NavigationMapper.diagnostics` reports the camera errors before (the
knowledge put in) and after adjustment against the simulated truth — a diagnostic, labelled so.
"""

from __future__ import annotations

import numpy as np

from . import MAPPERS, Mapper

ROTATION_SIGMA_FLOOR = 1e-9  # rad (0.0002 arcsec): a zero sigma means "exact", kept solvable
POSITION_SIGMA_FLOOR = 0.01  # m: a zero per-frame noise means the relative positions are exact
REPROJECTION_LOSS_PX = 1.0  # Cauchy scale of the reprojection terms
ROUNDS = 2  # triangulate + adjust


def _rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of an Eigen-ordered (x, y, z, w) quaternion, normalised first."""
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of ``R`` (accurate near the identity: atan2 of the sine and cosine parts)."""
    v = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s = np.linalg.norm(v)
    angle = np.arctan2(s, 0.5 * (np.trace(R) - 1.0))
    return v * (angle / s) if s > 1e-15 else v


def _cost_base():
    import pyceres

    return pyceres.CostFunction


def rotation_prior(R_known: np.ndarray, sigma: float, with_bias: bool):
    """Ceres cost of a frame's rotation against the known attitude (parameters: pose (7) [, bias (3)])."""

    class RotationPrior(_cost_base()):
        def __init__(self):
            super().__init__()
            self.set_num_residuals(3)
            self.set_parameter_block_sizes([7, 3] if with_bias else [7])

        def _value(self, q, b):
            r = _log(_rotation(q) @ R_known.T)
            return (r - b) / sigma if b is not None else r / sigma

        def Evaluate(self, parameters, residuals, jacobians):  # noqa: N802 (Ceres' name)
            q = np.array(parameters[0][:4])
            b = np.array(parameters[1]) if with_bias else None
            residuals[:] = self._value(q, b)
            if jacobians is not None:
                if jacobians[0] is not None:
                    J = np.zeros((3, 7))
                    J[:, :4] = _quaternion_jacobian(lambda qq: self._value(qq, b), q)
                    jacobians[0][:] = J.ravel()
                if with_bias and jacobians[1] is not None:
                    jacobians[1][:] = (-np.eye(3) / sigma).ravel()
            return True

    return RotationPrior()


def _quaternion_jacobian(f, q: np.ndarray, h: float = 1e-7) -> np.ndarray:
    """Central differences of the 3-vector ``f(q)`` over the four quaternion components (3 x 4): the one
    numerical derivative both prior terms need (their translation parts are analytic)."""
    J = np.zeros((3, 4))
    for k in range(4):
        e = np.zeros(4)
        e[k] = h
        J[:, k] = (f(q + e) - f(q - e)) / (2 * h)
    return J


def centre_prior(c_known: np.ndarray, sigma: float):
    """Ceres cost ``(c + d - c_known) / sigma`` of a frame's centre ``c = -R^T t`` (parameters: pose, d)."""

    class CentrePrior(_cost_base()):
        def __init__(self):
            super().__init__()
            self.set_num_residuals(3)
            self.set_parameter_block_sizes([7, 3])

        def Evaluate(self, parameters, residuals, jacobians):  # noqa: N802 (Ceres' name)
            pose, d = np.array(parameters[0]), np.array(parameters[1])
            q, t = pose[:4], pose[4:]
            centre = lambda qq: -_rotation(qq).T @ t  # noqa: E731
            residuals[:] = (centre(q) + d - c_known) / sigma
            if jacobians is not None:
                if jacobians[0] is not None:
                    J = np.zeros((3, 7))
                    J[:, :4] = _quaternion_jacobian(centre, q) / sigma
                    J[:, 4:] = -_rotation(q).T / sigma
                    jacobians[0][:] = J.ravel()
                if jacobians[1] is not None:
                    jacobians[1][:] = (np.eye(3) / sigma).ravel()
            return True

    return CentrePrior()


def offset_covariance(scene: dict, nav) -> np.ndarray:
    """Covariance (3, 3) of the orbit-determination offset in the body frame, from the error model's
    along-track / cross-track sigmas and the fly-by's axes at closest approach (as the knowledge draws it)."""
    from ...scene.navigation import _track_axes

    k = int(np.argmin(np.abs(np.asarray(scene["t_s"], float))))
    R_b = np.asarray(scene["R_body_from_icrf"], float)[k]
    axes = _track_axes(R_b @ np.asarray(scene["rel_v_mps"], float)[k], R_b @ np.asarray(scene["rel_r_m"], float)[k])
    along = nav.position_sigma if nav.along_track_sigma is None else nav.along_track_sigma
    cross = nav.position_sigma if nav.cross_track_sigma is None else nav.cross_track_sigma
    sig = np.maximum(np.array([along, cross, cross]), POSITION_SIGMA_FLOOR)
    return axes.T @ np.diag(sig ** 2) @ axes


def adjust(rec, R_known: dict, c_known: dict, scene: dict, nav, pixel_sigma: float = 1.0,
           refine_distortion: bool = False) -> dict:
    """Bundle adjustment of ``rec`` (in place) with the navigation prior terms.

    ``R_known`` / ``c_known`` map image ids to the known rotation (body -> camera) and centre [m].
    ``pixel_sigma`` is the image measurements' noise per axis [px]: Ceres' reprojection residuals are in
    pixels, so the priors' sigmas are divided by it to weigh both as the statistics say.
    ``refine_distortion``: the cameras' distortion coefficients are refined too (``intrinsics = 'estimate'``;
    focal length and principal point stay fixed).
    Returns the estimated offset ``d`` [m] (body frame), the shared misalignment [rad] and Ceres' summary.
    """
    import pyceres
    import pycolmap

    config = pycolmap.BundleAdjustmentConfig()
    for image_id in rec.reg_image_ids():
        config.add_image(image_id)
    if not refine_distortion:
        for camera_id in rec.cameras:
            config.set_constant_cam_intrinsics(camera_id)
    options = pycolmap.BundleAdjustmentOptions()
    options.refine_focal_length = options.refine_principal_point = False
    options.refine_extra_params = refine_distortion
    options.print_summary = False
    options.ceres.loss_function_type = pycolmap.LossFunctionType.CAUCHY
    options.ceres.loss_function_scale = REPROJECTION_LOSS_PX
    solver = options.ceres.solver_options
    solver.num_threads = 1  # reproducible
    solver.max_num_iterations = 100
    adjuster = pycolmap.create_default_ceres_bundle_adjuster(options, config, rec)
    problem = adjuster.problem
    sigma_rot = max(nav.attitude_sigma, ROTATION_SIGMA_FLOOR) / pixel_sigma
    sigma_pos = max(nav.position_noise, POSITION_SIGMA_FLOOR) / pixel_sigma
    offset = np.zeros(3)
    bias = np.zeros(3)
    with_bias = nav.attitude_bias > 0
    problem.add_parameter_block(offset, 3)
    problem.add_residual_block(pyceres.factors.NormalPrior(np.zeros(3),
                                                                     offset_covariance(scene, nav) / pixel_sigma ** 2), None, [offset])
    if with_bias:
        problem.add_parameter_block(bias, 3)
        cov = np.eye(3) * (nav.attitude_bias ** 2 / 3.0) / pixel_sigma ** 2
        problem.add_residual_block(pyceres.factors.NormalPrior(np.zeros(3), cov), None, [bias])
    costs = []  # the Python cost objects must outlive the solve
    for image_id in rec.reg_image_ids():
        pose = rec.frames[rec.image(image_id).frame_id].rig_from_world.params
        if not problem.has_parameter_block(pose):
            continue  # a frame that sees no point keeps its known pose
        if problem.is_parameter_block_constant(pose):
            problem.set_parameter_block_variable(pose)
        rot = rotation_prior(R_known[image_id], sigma_rot, with_bias)
        cen = centre_prior(c_known[image_id], sigma_pos)
        costs += [rot, cen]
        problem.add_residual_block(rot, None, [pose, bias] if with_bias else [pose])
        problem.add_residual_block(cen, None, [pose, offset])
    summary = pyceres.SolverSummary()
    pyceres.solve(solver, problem, summary)
    return {"offset_m": offset.copy(), "bias_rad": bias.copy(), "iterations": int(summary.num_successful_steps),
            "cost": float(summary.final_cost), "converged": summary.termination_type.name}


def camera_errors(rotations: np.ndarray, centres: np.ndarray, R_true: np.ndarray, c_true: np.ndarray) -> dict:
    """Attitude [arcsec] and position [m] errors of cameras against the truth: median, max; the
    pointing error (the boresight's direction, what places the points; the roll about the boresight of a
    narrow field that sees a small body is what the images tell least) and the position errors after
    removing their mean (what the relative geometry is worth)."""
    angles = np.array([np.linalg.norm(_log(R @ Rt.T)) for R, Rt in zip(rotations, R_true)])
    pointing = np.arccos(np.clip(np.einsum("ni,ni->n", rotations[:, 2], R_true[:, 2]), -1.0, 1.0))
    diff = centres - c_true
    rel = np.linalg.norm(diff - diff.mean(axis=0), axis=1)
    arcsec = np.degrees(angles) * 3600.0
    pos = np.linalg.norm(diff, axis=1)
    return {"attitude_arcsec_median": float(np.median(arcsec)), "attitude_arcsec_max": float(arcsec.max()),
            "pointing_arcsec_median": float(np.degrees(np.median(pointing)) * 3600.0),
            "position_m_median": float(np.median(pos)), "position_m_max": float(pos.max()),
            "relative_position_m_median": float(np.median(rel))}


def _check_estimated_distortion(params: np.ndarray, rec) -> None:
    """Refuse a refined OPENCV distortion that folds the field (too few points to estimate it)."""
    from ...render.optics import Lens, check_monotonic

    camera = next(iter(rec.cameras.values()))
    p = [float(v) for v in params]
    try:
        check_monotonic(Lens(int(camera.width), int(camera.height), p[0], p[2], p[3], k1=p[4], k2=p[5], p1=p[6],
                             p2=p[7]))
    except ValueError:
        raise RuntimeError(f"the estimated distortion (k1={p[4]:.4g}, k2={p[5]:.4g}, p1={p[6]:.3g}, p2={p[7]:.3g}) "
                           f"folds the field: {rec.num_points3D()} points are too few to estimate it") from None


class NavigationMapper(Mapper):
    """Triangulation from the known poses and a bundle adjustment with the navigation priors."""

    name = "navigation"
    kind = "navigation"
    frame = "body"
    needs_navigation = True
    version = 1
    libraries = ("pycolmap", "pyceres")

    def models(self, db_path, images, out, cfg, scene, token) -> dict:
        from ...scene.navigation import knowledge
        from ..frames import frame_index
        from ..sfm import known_pose_model, refine_distortion

        nav = _navigation(scene)
        known = knowledge(scene, nav)
        rotations, centres = known.R_cam_from_body.copy(), known.cam_pos_body_m.copy()
        rec, camera = None, None
        for _ in range(ROUNDS):
            token.check()
            rec = known_pose_model(db_path, images, out, rotations, centres, cfg.seed, token, camera_params=camera)
            if rec.num_points3D() == 0 and camera is not None:
                raise RuntimeError(f"no point triangulated with the estimated distortion (k1={camera[4]:.4g}, "
                                   f"k2={camera[5]:.4g}, p1={camera[6]:.3g}, p2={camera[7]:.3g}): the points "
                                   "do not constrain it (too few, or all near the centre of the field)")
            if rec.num_points3D() == 0:
                raise RuntimeError("no point triangulated from the known poses")
            ids = {image_id: frame_index(rec.image(image_id).name) for image_id in rec.reg_image_ids()}
            adjust(rec, {i: known.R_cam_from_body[k] for i, k in ids.items()},
                   {i: known.cam_pos_body_m[k] for i, k in ids.items()}, scene, nav, pixel_sigma(rec),
                   refine_distortion(cfg))
            if refine_distortion(cfg):  # the next round triangulates with the refined distortion
                camera = np.array(next(iter(rec.cameras.values())).params, copy=True)
                _check_estimated_distortion(camera, rec)
            for image_id, k in ids.items():
                rotations[k] = rec.image(image_id).cam_from_world().rotation.matrix()
                centres[k] = np.asarray(rec.image(image_id).projection_center())
        return {0: rec}

    def diagnostics(self, model, cfg, scene) -> dict:
        """The estimated orbit-determination offset, and the camera errors of the knowledge put in and of
        the adjusted model against the simulated truth (a diagnostic: a mission has no truth)."""
        from ...scene.navigation import knowledge
        from ..frames import frame_index

        known = knowledge(scene, _navigation(scene))
        ids = sorted(model.reg_image_ids())
        k = np.array([frame_index(model.image(i).name) for i in ids])
        R = np.array([model.image(i).cam_from_world().rotation.matrix() for i in ids])
        c = np.array([np.asarray(model.image(i).projection_center()) for i in ids])
        R_true, c_true = scene["R_cam_from_body"][k], scene["cam_pos_body_m"][k]
        points = np.array([p.xyz for p in model.points3D.values()], float).reshape(-1, 3)
        centre = centre_of_figure(points)
        offset_true = np.mean(c - c_true, axis=0)  # the model's common shift (diagnostic: uses the truth)
        return {"offset_estimate_m": [float(v) for v in np.mean(known.cam_pos_body_m[k] - c, axis=0)],
                # what optical navigation could add (not applied): the sparse points' sphere-fit centre as
                # the body origin's estimate, and its distance from the model's true offset
                "opnav_centre_m": None if centre is None else [float(v) for v in centre],
                "opnav_centre_error_m": None if centre is None else float(np.linalg.norm(centre - offset_true)),
                "errors_truth_diagnostic": {
                    "knowledge": camera_errors(known.R_cam_from_body[k], known.cam_pos_body_m[k], R_true, c_true),
                    "adjusted": camera_errors(R, c, R_true, c_true)}}


def centre_of_figure(points: np.ndarray, min_points: int = 20):
    """Centre of the least-squares sphere through ``points`` (algebraic fit), or None with too few points.

    Optical navigation's estimate of the body origin when centre of figure = centre of mass; from one
    side of the body it is biased by the shape's departure from a sphere.
    """
    if len(points) < min_points:
        return None
    A = np.column_stack([2 * points, np.ones(len(points))])
    b = np.einsum("ij,ij->i", points, points)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    return sol[:3]


def pixel_sigma(rec) -> float:
    """Noise per image axis [px] estimated from the mean reprojection error (the mean length of a 2D
    Gaussian error of sigma s per axis is s * sqrt(pi / 2)), floored at 0.05 px."""
    return max(float(rec.compute_mean_reprojection_error()) / np.sqrt(np.pi / 2.0), 0.05)


def _navigation(scene: dict):
    nav = scene.get("navigation")
    if nav is None or not nav.enabled:
        raise ValueError("the navigation mapper needs a [navigation] section")
    return nav


MAPPERS.register(NavigationMapper)
