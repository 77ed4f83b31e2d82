"""Running a rig on ROS 2: the graph runner and its child supervision, the recorder and its
ledger, lifecycle switching, recording a running rig, the rig lock and /dev/shm cleanup."""
