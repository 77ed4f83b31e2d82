"""ament_python / pip packaging for hydro_msgs_py."""

from setuptools import find_packages, setup

package_name = "hydro_msgs_py"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    # ROS and sibling hydro_* packages are declared in package.xml (and pinned in the
    # top-level requirements.txt); they are not listed here so that pip never looks
    # for a hydro_* name on a package index.
    install_requires=["numpy", "PyYAML", "mcap", "mcap-ros2-support", "zstandard", "lz4"],
    zip_safe=True,
    maintainer="hydro-rig maintainers",
    maintainer_email="hydro-rig@example.com",
    description="hydro-rig contract: topic names, QoS, units, core/message conversion, bag schema.",
    license="Apache-2.0",
    python_requires=">=3.11",
    entry_points={
        "console_scripts": [],
    },
)
