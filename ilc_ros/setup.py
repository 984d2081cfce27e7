"""ament_python package setup for ilc_ros (also pip-installable, non-editable)."""

import runpy
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

# The one node registry, executed by path: it imports nothing beyond the standard
# library, so this runs before the package's dependencies are installed.
REGISTRY = runpy.run_path(str(Path(__file__).resolve().parent / "ilc_ros" / "runner"
                              / "registry.py"))
PACKAGE = REGISTRY["PACKAGE"]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/urdf", glob("urdf/*.urdf")),
    ],
    install_requires=["setuptools", "numpy", "scipy", "pyyaml", "pin", "matplotlib",
                      "mcap", "mcap-ros2-support", "rosbags", "dask[distributed]", "optuna",
                      "foxglove-sdk"],
    # the example arms' URDFs (config/ur5.yaml, config/panda.yaml)
    extras_require={"arms": ["example-robot-data"]},
    zip_safe=True,
    maintainer="ilc_ros developers",
    maintainer_email="ilc_ros@example.com",
    description="Iterative learning control for robot arms on ROS 2 Jazzy",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": REGISTRY["console_scripts"](),
    },
)
