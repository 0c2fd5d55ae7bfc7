"""Scoring reconstructions against the truth: exact distances (:mod:`.distance`), alignment (:mod:`.align`,
:mod:`.tracks`), the observed surface (:mod:`.visibility`), metrics (:mod:`.metrics`) and figures.
"""

from ..colmap_log import apply_default as _quiet_colmap

_quiet_colmap()  # glog reads its level when pycolmap loads: set it before any module here imports pycolmap

