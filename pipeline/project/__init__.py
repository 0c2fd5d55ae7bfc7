"""Project files: schema, validation, load/save, migrations, studies, legacy import."""

from .io import Project, load_project, project_from_raw
from .schema import SCHEMA_VERSION, ProjectModel
from .validate import ProjectError

__all__ = [
    "Project", "ProjectError", "ProjectModel", "SCHEMA_VERSION",
    "load_project", "project_from_raw",
]
