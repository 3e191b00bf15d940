# A stamped boolean (the wheels driver's emergency stop, among others).
std_msgs/Header header
bool data
