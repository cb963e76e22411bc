"""ament_python package scanbot_sim_bridge."""

from glob import glob

from setuptools import find_packages, setup

package_name = "scanbot_sim_bridge"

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
    description="Procedural houses, pybullet world and robot, ground truth, batched ray caster, and the sim_bridge node.",
    license="Apache-2.0",
    extras_require={"test": ["pytest", "hypothesis"]},
    entry_points={
        "console_scripts": [
            "sim_bridge = scanbot_sim_bridge.sim_bridge_node:main",
            "sim_render = scanbot_sim_bridge.render_cli:main",
        ],
    },
)
