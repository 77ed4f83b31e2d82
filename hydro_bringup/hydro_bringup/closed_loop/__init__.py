"""The cores' closed loop without DDS: the direct engine (Python reference and compiled, no
rclpy), the scenario it runs, loaded as strictly as the nodes would take it, and the scenario
files found by name. running, analysis and benchmarks build on it; it imports none of them."""
