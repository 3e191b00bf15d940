# Encoder type
uint8 ENCODER_TYPE_ABSOLUTE = 0
uint8 ENCODER_TYPE_INCREMENTAL = 1

# Cumulative ticks of one wheel encoder, and ticks per revolution.
std_msgs/Header header
uint32 data
uint16 resolution
uint8 type
