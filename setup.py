"""Package layout. Everything installs under the name ``mvitac``: the repository's ``converters/``
folder becomes ``mvitac.converters`` and ``splits/`` (the published split files, data) becomes
``mvitac.splits``, so that a non-editable install finds them through importlib.resources."""

from setuptools import find_namespace_packages, find_packages, setup

CONVERTERS = ["mvitac.converters"] + [f"mvitac.converters.{p}" for p in find_packages("converters")]
# The split folders hold data (json, md; the official TAG lists as txt with their LICENSE and
# SHA256SUMS) and their generating scripts, not modules.
SPLITS = ["mvitac.splits"] + [f"mvitac.splits.{p}" for p in
                              find_namespace_packages("splits", exclude=["*__pycache__*"])]

setup(
    packages=find_packages(include=["mvitac", "mvitac.*"]) + CONVERTERS + SPLITS,
    package_dir={"mvitac.converters": "converters", "mvitac.splits": "splits"},
    package_data={package: ["*.md", "*.json", "*.py", "*.txt", "LICENSE", "SHA256SUMS"]
                  for package in SPLITS},
)
