"""The robot side of the AIDO agent protocol, so unmodified AIDO agents can drive the robot."""
