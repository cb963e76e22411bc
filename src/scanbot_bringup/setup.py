"""ament_python package scanbot_bringup."""

from glob import glob

from setuptools import find_packages, setup

package_name = "scanbot_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        (
            "share/" + package_name + "/config",
            glob("config/*.yaml") + glob("config/*.json") + glob("config/*.rviz"),
        ),
        ("share/" + package_name + "/launch", glob("launch/*.launch.yaml")),
    ],
    package_data={package_name: ["*.xml", "*.yaml", "*.json"]},
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="ScanBot developers",
    maintainer_email="dev@scanbot.invalid",
    description="ScanBot graph description, process launcher, in-process episode runner, bag record/replay, evaluation CLI.",
    license="Apache-2.0",
    extras_require={
        "test": ["pytest", "hypothesis"],
        # `scanbot evaluate --backend ray` (scanbot_common/backends.py); pinned in requirements.txt
        "ray": ["ray[client]>=2.60"],
    },
    entry_points={
        "console_scripts": [
            "scanbot = scanbot_bringup.cli:main",
            "recorder = scanbot_bringup.recorder_node:main",
            "mission = scanbot_bringup.mission_node:main",
        ],
    },
)
