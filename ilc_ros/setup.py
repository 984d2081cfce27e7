"""ament_python package setup for ilc_ros (also pip-installable, non-editable)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "ilc_ros"
NODES = [
    "sim_plant_node",
    "id_controller_node",
    "pd_controller_node",
    "ilc_controller_node",
    "effort_mixer_node",
    "iteration_manager_node",
    "bag_recorder_node",
    "live_view_node",
]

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
                      "mcap", "mcap-ros2-support", "rosbags", "foxglove-sdk"],
    zip_safe=True,
    maintainer="ilc_ros developers",
    maintainer_email="ilc_ros@example.com",
    description="Iterative learning control for robot arms on ROS 2 Jazzy",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [f"{n} = {PACKAGE}.nodes.{n}:main" for n in NODES]
        + [f"ilc_run_experiment = {PACKAGE}.cli:main", f"ilc_report = {PACKAGE}.report:main"],
    },
)
