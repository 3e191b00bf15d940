# Velocity command of a differential-drive Duckiebot (linear m/s, angular rad/s).
std_msgs/Header header
float32 v
float32 omega
