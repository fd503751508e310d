from glob import glob

from setuptools import find_packages, setup

package_name = "cugro_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="cugro_ros developers",
    maintainer_email="dev@cugro-ros.invalid",
    description="ROS 2 node suite for continual offline RL with CuGRO.",
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "simulator = cugro_ros.ros.executables:simulator",
            "collector = cugro_ros.ros.executables:collector",
            "recorder = cugro_ros.ros.executables:recorder",
            "learner = cugro_ros.ros.executables:learner",
            "policy = cugro_ros.ros.executables:policy",
            "robot_recorder = cugro_ros.ros.executables:robot_recorder",
            "cugro = cugro_ros.cli:main",
        ],
    },
)
