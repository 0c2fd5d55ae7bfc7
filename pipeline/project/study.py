"""Expansion of a study (sweep axes) into individual runs.

``[study.axes]`` maps a dotted field path, or a whole section, to a list of
values; ``mode = "product"`` takes the Cartesian product, ``"zip"`` pairs the
lists element by element. Each run is a complete, validated project whose
``study.axes`` is empty, so runs share every upstream cache entry whose
parameters they share.
"""

from __future__ import annotations

import copy
import itertools
import math
from dataclasses import dataclass

from ..canonical import content_key
from .io import Project, project_from_raw, set_path
from .validate import ProjectError

MAX_RUNS = 10_000  # runs one study may expand to


@dataclass(frozen=True)
class StudyRun:
    """One point of a study.

    Attributes
    ----------
    run_id : str
        Stable identifier (index and hash of the overrides).
    label : str
        Human-readable ``path=value`` list.
    overrides : dict
        Dotted path -> value as written in the file.
    project : Project
        The validated project of this run.
    """

    run_id: str
    label: str
    overrides: dict
    project: Project


def _label_value(value) -> str:
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}={_label_value(v)}" for k, v in value.items()) + "}"
    return str(value)


def expand_study(project: Project) -> list[StudyRun]:
    """Expand ``project.model.study`` into runs (a single run ``main`` without axes).

    Raises
    ------
    ProjectError
        When the axes have different lengths in zip mode, an axis is empty,
        or a run's values are invalid (the message names the run).
    """
    axes = project.model.study.axes
    if not axes:
        return [StudyRun("main", "main", {}, project)]
    names = list(axes)
    for name in names:
        if not axes[name]:
            raise ProjectError(f"study.axes.{name}: expected a non-empty list of values", f"study.axes.{name}")
    if project.model.study.mode == "zip":
        lengths = {len(axes[n]) for n in names}
        if len(lengths) != 1:
            raise ProjectError("study.axes: mode = 'zip' needs lists of equal length", "study.axes")
        count = lengths.pop()
    else:
        count = math.prod(len(axes[n]) for n in names)
    if count > MAX_RUNS:  # counted before anything is expanded: 100^5 combinations must not fill the memory
        sizes = " x ".join(str(len(axes[n])) for n in names)
        raise ProjectError(f"study.axes: {count} runs ({sizes}, mode = '{project.model.study.mode}') is more than "
                           f"{MAX_RUNS}; split the study or use mode = 'zip'", "study.axes")
    if project.model.study.mode == "zip":
        combos = list(zip(*(axes[n] for n in names)))
    else:
        combos = list(itertools.product(*(axes[n] for n in names)))
    base = copy.deepcopy(project.raw)
    base.setdefault("study", {})["axes"] = {}
    runs = []
    width = len(str(len(combos)))
    for index, combo in enumerate(combos):
        overrides = dict(zip(names, combo))
        raw = copy.deepcopy(base)
        for dotted, value in overrides.items():
            set_path(raw, dotted, value)
        label = ", ".join(f"{k}={_label_value(v)}" for k, v in overrides.items())
        try:
            run_project = project_from_raw(raw, project.path)
        except ProjectError as exc:
            raise ProjectError(f"study run {index + 1} ({label}): {exc}", exc.field) from None
        run_id = f"r{index + 1:0{width}d}-{content_key(overrides)[:8]}"
        runs.append(StudyRun(run_id, label, overrides, run_project))
    return runs
