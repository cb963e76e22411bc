"""ament_python package scanbot_local_planner."""

from glob import glob

from setuptools import find_packages, setup

package_name = "scanbot_local_planner"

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
    description="Local next-best-view policy (learned and greedy) and its training; the local_policy node.",
    license="Apache-2.0",
    extras_require={"test": ["pytest", "hypothesis"]},
    entry_points={
        "console_scripts": [
            "local_policy = scanbot_local_planner.local_policy_node:main",
        ],
    },
)
