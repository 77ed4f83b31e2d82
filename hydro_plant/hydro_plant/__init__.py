"""hydro-rig plant: electro-hydraulic servo actuator model and its ROS 2 node."""
