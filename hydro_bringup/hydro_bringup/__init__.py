"""hydro-rig bringup: the `hydro` command and the layouts it runs (docs/design.md)."""
