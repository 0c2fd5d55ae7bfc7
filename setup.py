"""Package layout for setuptools (the metadata is in pyproject.toml).

``resources/`` (example projects, shape models) lives at the repository root in a checkout and is installed
as package data ``pipeline/_resources/`` (found by :func:`pipeline.resources.resource_dir`).
"""

from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["pipeline*", "app*", "viewer*"]) + ["pipeline._resources"],
    package_dir={"pipeline._resources": "resources"},
    package_data={"pipeline._resources": ["examples/*.sispo", "shapes/*.obj", "shapes/*.md"]},
)
