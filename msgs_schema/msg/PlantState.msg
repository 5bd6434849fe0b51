# Optional true plant state at selected FE nodes, step k: the perturbation about the
# steady state (dF, dM, dV, dOmega, as the paper's Fig. 10 plots them).
std_msgs/Header header
# Control step index k.
uint64 k
# 1-based FE node numbers; the arrays below have len(nodes) rows.
uint32[] nodes
# Each array has layout (len(nodes), 3), row-major, components in the B frame, SI units:
# internal force F (N), internal moment M (N*m), velocity V (m/s), angular velocity omega (rad/s).
float64[] f
float64[] m
float64[] v
float64[] omega
# SHA-256 digest (hex) of the design the publishing node runs (blade content + design
# parameters, blade_model.control.digest): every loop node refuses another design's messages.
string design
