"""Reconstruction of the body from the received frames (pycolmap SfM, CPU dense stereo, Poisson).

Modules: :mod:`.frames` (frames and intrinsics), :mod:`.sfm` (database, mappers, candidates),
:mod:`.dense` (semi-global matching on rectified pairs), :mod:`.surface` (normals, Poisson, trimming,
exports) and :mod:`.diagnose` (plain-language diagnoses of hard cases). Heavy libraries (pycolmap,
OpenCV, SciPy, trimesh) are imported inside functions so ``import pipeline`` stays light.
"""

from ..colmap_log import apply_default as _quiet_colmap

_quiet_colmap()  # glog reads its level when pycolmap loads: set it before any module here imports pycolmap

