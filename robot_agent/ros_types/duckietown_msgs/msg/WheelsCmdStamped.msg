# Wheel velocity command, left and right (the wheels driver's input).
std_msgs/Header header
float32 vel_left
float32 vel_right
