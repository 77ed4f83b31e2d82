"""`hydro bench`: the rclpy floor, the direct engine, the cost of several rigs, the table."""
