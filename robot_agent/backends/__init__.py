"""Backends: what the agent drives. ``sim`` (the default) or ``ros`` (ROS 2 Jazzy)."""
