"""Incremental mapping with position priors from the trajectory (``prior``, sigma ``prior_sigma``).

The model comes out in the body-fixed frame and metric scale. On a straight fly-by the camera centres are
nearly collinear, so position priors leave the model free to roll about the track.
"""

from __future__ import annotations

from . import MAPPERS, Mapper


class PriorMapper(Mapper):
    """Incremental SfM with camera-position priors."""

    name = "prior"
    kind = "sfm"
    frame = "body"
    needs_priors = True

    def models(self, db_path, images, out, cfg, scene, token) -> dict:
        import pycolmap

        from ..sfm import colmap_cancellation, incremental_options, refine_distortion

        with colmap_cancellation(token) as ct:
            return pycolmap.incremental_mapping(db_path, images, out, incremental_options(cfg.seed, True, refine_distortion(cfg)),
                                                cancellation_token=ct)


MAPPERS.register(PriorMapper)
