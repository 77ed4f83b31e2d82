"""hydro-rig bringup: the `hydro` command (cli, usage) over closed_loop (the direct engine),
running (the ROS 2 graph), analysis (bags to metrics, reports, figures, replay) and benchmarks."""
