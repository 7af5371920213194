"""vbi_ros: on-vehicle bridge detection over ROS 2 (ament_python, also pip-installable without ROS)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "vbi_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    description="Bridge entry/exit detection from two axle accelerometers, with a VBI simulator and ROS 2 nodes",
    long_description=open("README.md", encoding="utf-8").read(),
    long_description_content_type="text/markdown",
    license="Apache-2.0",
    python_requires=">=3.10",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*", "sim_node", "sim_node.*"]),
    package_data={PACKAGE: ["config/*.yaml", "data/*.json", "data/*.yaml"]},
    include_package_data=True,
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
        (f"share/{PACKAGE}/config", glob(f"{PACKAGE}/config/*.yaml")),  # single source: package data
        (f"share/{PACKAGE}/bags/references", glob("bags/references/*.npz")),
    ],
    install_requires=[
        "numpy>=1.24",
        "scipy>=1.10",
        "numba>=0.59",
        "rosbags>=0.11.9,<0.12",  # the bag writer extends rosbags 0.11 MCAP storage internals
        "mcap>=1.1",
        "pyyaml>=6",
        "matplotlib>=3.7",
    ],
    extras_require={
        # The ROS 2 Jazzy client library from PyPI wheels. A native Jazzy install (colcon) brings its own.
        "ros": ["ros-jazzy-rclpy[fastrtps]==7.1.6", "ros-jazzy-common-interfaces==5.3.6"],
        "fleet": ["dask[distributed]>=2024.1", "pyarrow>=14", "paho-mqtt>=2.0"],
        "test": ["pytest>=7", "amqtt>=0.11", "ruff>=0.5", "mypy>=1.8"],
    },
    zip_safe=False,
    entry_points={
        "console_scripts": [
            "vbi-ros = vbi_ros.cli:main",
            "detector_node = vbi_ros.ros.detector_node:main",
            "sim_node = sim_node.sim_node:main",
        ],
    },
)
