# Actuator command of control step k, published by the controller.
std_msgs/Header header
# Control step index k of the estimate this command was computed from.
uint64 k
# Commanded voltage rate per actuator, in V/s, in the blade model's actuator order
# (the `ua` vector of blade_model; ATR: 24 = 6 stations x 4 AFCs).
float64[] ua_dot
# Resulting actuator voltage per actuator, in V, same layout as ua_dot.
float64[] ua
# SHA-256 digest (hex) of the design the publishing node runs (blade content + design
# parameters, blade_model.control.digest): every loop node refuses another design's messages.
string design
# Authentication tag: HMAC-SHA256 (hex) under the run's key of the topic name and every byte
# of this message before this field (blade_node_base.auth); empty when authentication is off.
string auth
