"""Package discovery. ``splits/`` (published split files, data) installs as the package
``mvitac_splits`` so that a non-editable install finds them through importlib.resources."""

from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["mvitac", "mvitac.*", "converters", "converters.*"])
    + ["mvitac_splits"],
    package_dir={"mvitac_splits": "splits"},
    package_data={"mvitac_splits": ["*.md", "*.json", "*/*.json", "*/*.md", "*/*.py", "*.py"]},
)
