"""Package layout for setuptools (the metadata is in pyproject.toml).

``resources/`` (example projects, shape models) lives at the repository root in a checkout and is installed
as package data ``pipeline/_resources/`` (found by :func:`pipeline.resources.resource_dir`).
"""

from setuptools import find_packages, setup

RESOURCE_DATA = {
    "pipeline._resources": [],
    "pipeline._resources.examples": ["*.sispo", "*.oem", "*.aem", "*.tm", "*.bsp", "*.bc", "*.tsc", "*.tf"],
    "pipeline._resources.shapes": ["*.obj", "*.md"],
}

setup(
    packages=find_packages(include=["pipeline*", "app*", "viewer*"]) + list(RESOURCE_DATA),
    package_dir={"pipeline._resources": "resources"},  # its sub-folders follow
    package_data=RESOURCE_DATA,
)
