"""robot_agent: the process that owns a robot (simulated or ROS 2) and serves the robot link."""
