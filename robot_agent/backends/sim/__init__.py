"""The simulated Duckiebot: a Duckietown map, differential-drive kinematics, sensors, a camera."""
