"""ament_python package scanbot_perception."""

from glob import glob

from setuptools import find_packages, setup

package_name = "scanbot_perception"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
    ],
    package_data={package_name: ["*.xml", "*.yaml", "*.json"]},
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="ScanBot developers",
    maintainer_email="dev@scanbot.invalid",
    description="Pose estimation (KISS-ICP on odometry), Open3D TSDF fusion, instance object map, 2D quality map; slam_fusion and quality_map nodes.",
    license="Apache-2.0",
    extras_require={"test": ["pytest", "hypothesis"]},
    entry_points={
        "console_scripts": [
            "slam_fusion = scanbot_perception.slam_fusion_node:main",
            "quality_map = scanbot_perception.quality_map_node:main",
        ],
    },
)
