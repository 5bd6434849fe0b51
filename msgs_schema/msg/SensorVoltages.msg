# Sensor voltages of one control step, published by the plant simulation.
# header.stamp: sim time (lockstep) or wall time (real-time mode) of step k; header.frame_id:
# empty (the loop messages carry no spatial frame).
std_msgs/Header header
# Control step index k (0-based, +1 per control period).
uint64 k
# Sensor output voltage per sensor channel, in V (length = number of channels).
float64[] us
# Step index j of the actuator command the plant applied over [k-1, k) (-1: none, zero rate;
# j = k-1-d when the command of the loop delay d arrived in time, an older one after a missed
# deadline).
int64 applied_k
# The voltage rate (V/s) the plant applied over [k-1, k) for that command, before the plant's
# own command noise (what the estimator predicts with), actuator order as ActuatorCommand;
# zeros when applied_k = -1.
float64[] applied_ua_dot
# SHA-256 digest (hex) of the design the publishing node runs (blade content + design
# parameters, blade_model.control.digest): every loop node refuses another design's messages.
string design
# Authentication tag: HMAC-SHA256 (hex) under the run's key of the topic name and every byte
# of this message before this field (blade_node_base.auth); empty when authentication is off.
string auth
