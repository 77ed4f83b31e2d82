"""Running the topic graph on ROS 2: the graph runner, its node processes, the recorder, the end
of a run, lifecycle switching, joining a rig (hydro record), /dev/shm cleanup; docs/design.md."""
