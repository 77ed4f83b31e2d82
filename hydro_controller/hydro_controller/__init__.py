"""hydro-rig controller: sliding-mode position control laws and their ROS 2 node."""
