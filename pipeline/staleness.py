"""Which stages of a project are stale: cache keys without the cache (no GUI, no run).

The GUI asks this after every edit: a stage is *stale* when its cache key has no
committed entry; it *changed* when its key differs from the key it had before the
edit (only stages whose output-affecting parameters, inputs or upstream keys
changed). Computing keys reads only the stages' input files (content hashes).
"""

from __future__ import annotations

from dataclasses import dataclass

from .cache import Cache, Entry
from .graph import Graph
from .stage import compute_key


@dataclass(frozen=True)
class StageState:
    """Cache state of one stage for one project.

    Attributes
    ----------
    name : str
        Stage name.
    key : str
        The stage's cache key for the project.
    entry : Entry or None
        The committed entry, when the stage is up to date.
    error : str
        Why the key could not be computed (e.g. a missing input file); '' otherwise.
    """

    name: str
    key: str
    entry: Entry | None
    error: str = ""

    @property
    def stale(self) -> bool:
        """True when the stage must run (no entry for its key)."""
        return self.entry is None


def stage_states(project, graph: Graph, cache: Cache) -> dict[str, StageState]:
    """Key and cache entry of every stage of ``graph`` for ``project``, in graph order.

    Parameters
    ----------
    project : Project
        A loaded, validated project.
    graph : Graph
        The stage graph (e.g. :func:`pipeline.stages.default_graph`).
    cache : Cache
        Where entries are looked up.

    Returns
    -------
    dict
        Stage name -> :class:`StageState`. A stage downstream of one whose key
        could not be computed is reported with the same error.
    """
    states: dict[str, StageState] = {}
    for name, stage in graph.stages.items():
        failed = [states[d] for d in stage.depends_on if states[d].error]
        if failed:
            states[name] = StageState(name, "", None, failed[0].error)
            continue
        try:
            key = compute_key(stage, project, {d: states[d].key for d in stage.depends_on})
        except (OSError, ValueError) as exc:
            states[name] = StageState(name, "", None, f"{type(exc).__name__}: {exc}")
            continue
        states[name] = StageState(name, key, cache.peek(key))  # metadata checked; a run hashes the files
    return states


def changed_stages(before: dict[str, StageState], after: dict[str, StageState]) -> list[str]:
    """Stages whose key differs between two :func:`stage_states` results (graph order)."""
    return [name for name, state in after.items() if name not in before or before[name].key != state.key]
