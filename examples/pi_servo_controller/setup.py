"""ament_python / pip packaging for pi_servo_controller."""

from setuptools import find_packages, setup

package_name = "pi_servo_controller"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", ["config/pi_servo.yaml"]),
        ("share/" + package_name + "/launch", ["launch/pi_servo.launch.py"]),
    ],
    # rclpy and the message packages come from ROS (package.xml); numba, if importable, only
    # compiles the law for the composed rig.
    install_requires=[],
    zip_safe=True,
    maintainer="hydro-rig maintainers",
    maintainer_email="hydro-rig@example.com",
    description="Example hydro-rig controller: a PI position loop with velocity feedback.",
    license="Apache-2.0",
    python_requires=">=3.11",
    entry_points={
        "console_scripts": [
            "pi_servo_controller_node = pi_servo_controller.node:main",
        ],
        "hydro_rig.laws": [
            "pi_servo = pi_servo_controller.law:PiServoLaw",
        ],
    },
)
