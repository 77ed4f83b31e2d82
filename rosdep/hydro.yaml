# rosdep keys that rosdistro's python.yaml does not define (yet), in its `-pip` convention:
#   echo "yaml file://$PWD/rosdep/hydro.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-hydro.list
#   rosdep update && rosdep install --from-paths . --ignore-src -y
# Versions are pinned in requirements.txt.
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-mcap-ros2-support-pip:
  debian:
    pip:
      packages: [mcap-ros2-support]
  ubuntu:
    pip:
      packages: [mcap-ros2-support]
# numba from PyPI, not Debian's python3-numba: it must be built for the numpy we pin.
python3-numba-pip:
  debian:
    pip:
      packages: [numba]
  ubuntu:
    pip:
      packages: [numba]
# dask and distributed from PyPI: hydro sweep --scheduler (Debian's are older than the pins).
python3-dask-pip:
  debian:
    pip:
      packages: [dask]
  ubuntu:
    pip:
      packages: [dask]
python3-distributed-pip:
  debian:
    pip:
      packages: [distributed]
  ubuntu:
    pip:
      packages: [distributed]
python3-foxglove-sdk-pip:
  debian:
    pip:
      packages: [foxglove-sdk]
  ubuntu:
    pip:
      packages: [foxglove-sdk]
# zstandard and lz4 from PyPI: compressed bag chunks (Debian's are older than the pins).
python3-zstandard-pip:
  debian:
    pip:
      packages: [zstandard]
  ubuntu:
    pip:
      packages: [zstandard]
python3-lz4-pip:
  debian:
    pip:
      packages: [lz4]
  ubuntu:
    pip:
      packages: [lz4]
