"""hydro-rig bringup: graph runner, direct engine, metrics and the `hydro` command."""
