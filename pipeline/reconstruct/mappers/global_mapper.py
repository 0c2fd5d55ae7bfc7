"""GLOMAP-style global mapping (rotation averaging + global positioning), intrinsics fixed (``global``)."""

from __future__ import annotations

from . import MAPPERS, Mapper


class GlobalMapper(Mapper):
    """Global SfM (pycolmap), one thread for reproducible runs."""

    name = "global"
    kind = "sfm"

    def models(self, db_path, images, out, cfg, scene, token) -> dict:
        import pycolmap

        from ..sfm import global_options, refine_distortion

        return pycolmap.global_mapping(db_path, images, out, global_options(cfg.seed, refine_distortion(cfg)))


MAPPERS.register(GlobalMapper)
