"""ament_python / pip packaging for hydro_bringup."""

from glob import glob

from setuptools import find_packages, setup

package_name = "hydro_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        # config/ is the repository's top-level config/ (a symlink): the scenarios, found by
        # name (`hydro run fig7`) and usable with `ros2 run ... --params-file`.
        ("share/" + package_name + "/config", sorted(glob("config/*.yaml"))),
        ("share/" + package_name + "/launch", ["launch/rig.launch.py"]),
    ],
    # ROS and sibling hydro_* packages are declared in package.xml (and pinned in the
    # top-level requirements.txt); they are not listed here so that pip never looks
    # for a hydro_* name on a package index.
    install_requires=["numpy", "PyYAML", "matplotlib", "mcap", "mcap-ros2-support",
                      "tqdm", "numba", "dask", "distributed", "foxglove-sdk"],
    zip_safe=True,
    maintainer="hydro-rig maintainers",
    maintainer_email="hydro-rig@example.com",
    description="hydro-rig bringup: graph runner, direct engine, metrics and the `hydro` command.",
    license="Apache-2.0",
    python_requires=">=3.11",
    entry_points={
        "console_scripts": [
            "hydro = hydro_bringup.cli:main",
        ],
    },
)
