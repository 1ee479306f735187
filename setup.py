"""Only the package list lives here (pyproject.toml has the rest): setuptools' `find` in
pyproject.toml cannot add the packages that `[tool.setuptools.package-dir]` maps from
top-level folders, and a hand-written list would miss the sub-packages added later.
Namespace packages, so that the folders of data (scenarios, static pages, the sim's
configuration) are packages too and setuptools has no folder it warns it would ignore."""

from setuptools import find_namespace_packages, setup

# the top-level folders installed as ncpost/machine_profiles and ncpost/sample_programs
SHIPPED_FOLDERS = {"ncpost.machine_profiles": "machine_profiles",
                   "ncpost.sample_programs": "sample_programs"}


def shipped_packages() -> list[str]:
    found = find_namespace_packages(include=["ncpost", "ncpost.*"], exclude=["*__pycache__*"])
    for package, folder in SHIPPED_FOLDERS.items():
        found += [package] + [f"{package}.{sub}" for sub in
                              find_namespace_packages(where=folder, exclude=["*__pycache__*"])]
    return found


setup(packages=shipped_packages())
