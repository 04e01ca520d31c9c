from glob import glob

from setuptools import find_packages, setup

package_name = "rrr3_bag"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml", *glob("README.md")]),
        ("share/" + package_name, ["config/fastdds_udp_readers.xml"]),
        # The executables as plain files where ros2 run looks: their first lines handle a signal before the
        # (slow) imports; a console_scripts wrapper would first import importlib.metadata or pkg_resources.
        ("lib/" + package_name, ["bin/recorder_node", "bin/playback_node"]),
    ],
    install_requires=["setuptools"],
    extras_require={"test": ["pytest"]},
    tests_require=["pytest"],
    zip_safe=True,
    maintainer="rrr3 developers",
    maintainer_email="rrr3@example.com",
    description="Recording and playback: an MCAP recorder and player in rosbag2's format, the writer, "
    "the reader, schema text and recover.",
    license="Apache-2.0",
)
