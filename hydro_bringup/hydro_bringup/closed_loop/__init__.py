"""The cores' closed loop without DDS: the direct engine (Python reference and compiled), the
scenario it runs, loaded strictly, and the scenario files found by name. Everything else in
hydro_bringup (running, analysis, benchmarks) builds on it; nothing here imports rclpy."""
