"""hydro-rig observer: sliding-mode state observer and its ROS 2 node."""
