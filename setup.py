"""Packaging beyond ``pyproject.toml``: the Hydra configs of the top-level ``conf/`` ship inside the
wheel as ``uavtrack_rl/conf`` (where :data:`uavtrack_rl.CONF_DIR` finds them in an installed copy)."""

from setuptools import find_packages, setup

setup(
    packages=[*find_packages(include=["uavtrack_rl", "uavtrack_rl.*"]), "uavtrack_rl.conf"],
    package_dir={"uavtrack_rl.conf": "conf"},
    package_data={"uavtrack_rl.conf": ["*.yaml", "**/*.yaml"]},
)
