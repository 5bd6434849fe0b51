# Sensor voltages of one control step, published by the plant simulation.
# header.stamp: sim time (lockstep) or wall time (real-time mode) of step k.
std_msgs/Header header
# Control step index k (0-based, +1 per control period).
uint64 k
# Sensor output voltage per sensor channel, in V (length = number of channels).
float64[] us
