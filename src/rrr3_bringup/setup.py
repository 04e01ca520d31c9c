from glob import glob

from setuptools import find_packages, setup

package_name = "rrr3_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml", *glob("README.md")]),
        ("share/" + package_name + "/config/paper", glob("config/paper/*.yaml")),
        ("share/" + package_name + "/config/studies", glob("config/studies/*.yaml")),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        ("share/" + package_name + "/rviz", glob("rviz/*.rviz")),
        ("bin", ["bin/rrr3"]),  # colcon puts <prefix>/bin on PATH: `rrr3` from any directory
        # The executables as plain files where ros2 run looks: their first lines handle a signal before the
        # (slow) imports; a console_scripts wrapper would first import importlib.metadata or pkg_resources.
        ("lib/" + package_name, ["bin/loop_container"]),
    ],
    package_data={package_name: ["*.yaml"]},
    install_requires=["setuptools"],
    extras_require={"test": ["pytest"]},  # colcon test runs pytest (else unittest, which finds nothing)
    tests_require=["pytest"],
    zip_safe=True,
    maintainer="rrr3 developers",
    maintainer_email="rrr3@example.com",
    description="Experiment runner, offline closed-loop simulator, analysis and report.",
    license="Apache-2.0",
)
