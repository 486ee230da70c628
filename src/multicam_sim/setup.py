"""ament_python package (built by colcon in ros2_ws, installed editable in .venv)."""

from setuptools import find_packages, setup

package_name = "multicam_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="multicam developers",
    maintainer_email="multicam@example.org",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim_node = multicam_sim.nodes.sim_node:main",
            "magnet_driver_node = multicam_sim.nodes.magnet_driver_node:main",
            "lifecycle_manager = multicam_sim.nodes.lifecycle_manager:main",
        ],
        "multicam.magnet_backends": [
            "sim = multicam_sim.magnet.backends:SimBackend",
            "bridge = multicam_sim.magnet.backends:BridgeBackend",
            "ros2_control = multicam_sim.magnet.ros2_control:Ros2ControlBackend",
        ],
    },
)
