"""COLMAP's incremental mapper with the instrument's intrinsics held fixed (``incremental``)."""

from __future__ import annotations

from . import MAPPERS, Mapper


class IncrementalMapper(Mapper):
    """Incremental SfM (pycolmap), one thread for reproducible runs."""

    name = "incremental"
    kind = "sfm"

    def models(self, db_path, images, out, cfg, scene, token) -> dict:
        import pycolmap

        from ..sfm import colmap_cancellation, incremental_options, refine_distortion

        with colmap_cancellation(token) as ct:
            return pycolmap.incremental_mapping(db_path, images, out, incremental_options(cfg.seed, refine_distortion=refine_distortion(cfg)),
                                                cancellation_token=ct)


MAPPERS.register(IncrementalMapper)
