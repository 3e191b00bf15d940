# LED pattern for the LED driver: named colours, RGBA values and masks.
std_msgs/Header header
string[] color_list
std_msgs/ColorRGBA[] rgb_vals
int8[] color_mask
float32 frequency
int8[] frequency_mask
