"""Scoring reconstructions against the truth: exact distances (:mod:`.distance`), alignment (:mod:`.align`,
:mod:`.tracks`), the observed surface (:mod:`.visibility`), metrics (:mod:`.metrics`) and figures.
"""
