# Kalman estimate of the modal state of the reduced design model after the update at step k.
std_msgs/Header header
# Control step index k.
uint64 k
# Modal state estimate x_hat of the reduced design model (length = design-model order),
# in the design model's own (modal) coordinates.
float64[] x_hat
# Euclidean norm of the innovation us_k - C x_hat_k|k-1, in V.
float64 innovation_norm
# Trace of the estimate error covariance P_k|k (units of x_hat squared).
float64 covariance_trace
# SHA-256 digest (hex) of the design the publishing node runs (blade content + design
# parameters, blade_model.control.digest): every loop node refuses another design's messages.
string design
# Authentication tag: HMAC-SHA256 (hex) under the run's key of the topic name and every byte
# of this message before this field (blade_node_base.auth); empty when authentication is off.
string auth
