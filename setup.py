"""octo_ros: installable with pip (PyPI wheels of ROS 2 Jazzy) and buildable by colcon (ament_python)."""
from glob import glob

from setuptools import find_packages, setup

package_name = "octo_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/config/sros2", glob("config/sros2/*.xml")),   # the SROS2 policy (README)
    ],
    package_data={package_name: ["../config/*.yaml", "../config/sros2/*.xml"]},
    python_requires=">=3.10",
    # Inside a ROS workspace rclpy and the message packages come from the ROS install (package.xml);
    # outside one, the `ros` extra brings the PyPI wheels of ROS 2 Jazzy.
    install_requires=["setuptools", "numpy>=1.24", "scipy>=1.10", "PyYAML>=6", "matplotlib>=3.7"],
    extras_require={
        # rosbags writes rosbag2 bags (metadata.yaml, Jazzy message definitions); mcap writes and
        # stream-reads the MCAP file under it (octo_ros.recording)
        "ros": ["ros-jazzy-rclpy[fastrtps]", "ros-jazzy-common-interfaces", "rosbags>=0.11,<0.12", "mcap>=1.6,<2"],
        "test": ["pytest>=7", "ruff>=0.5"],
    },
    zip_safe=True,
    maintainer="octo_ros developers",
    maintainer_email="octo_ros@example.org",
    description="Octopus-inspired hyper-redundant Gough-Stewart arm: kinematics, control and a ROS 2 node graph",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "simulator = octo_ros.nodes.simulator:main",
            "segment = octo_ros.nodes.segment:main",
            "tip_vision = octo_ros.nodes.tip_vision:main",
            "controller = octo_ros.nodes.controller:main",
            "container = octo_ros.launch.container:main",
            "launch_arm = octo_ros.cli.launch_arm:main",
            "simulate = octo_ros.cli.simulate:main",
        ],
    },
)
