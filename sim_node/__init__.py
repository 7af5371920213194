"""sim_node: plays a simulated drive live over ROS 2 (the stand-in for a real vehicle)."""
