# External loads applied to the blade during control step k (the paper's w, Fig. 3).
std_msgs/Header header
# Control step index k.
uint64 k
# Number of finite elements N; w has exactly 6 * n_elements entries.
uint32 n_elements
# Layout (n_elements, 6), row-major: row n = [f1 f2 f3 m1 m2 m3] of element n+1,
# the resultant force (N) and moment (N*m) applied uniformly along that element,
# components in the b frame (w = {f^1, m^1, ..., f^N, m^N}).
float64[] w
# SHA-256 digest (hex) of the design the publishing node runs (blade content + design
# parameters, blade_model.control.digest): every loop node refuses another design's messages.
string design
