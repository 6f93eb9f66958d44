# Loop-closure residual of a connection cut to turn the connection graph into a tree
# (generalisation of the paper's eq. (6)): the two connector edges should coincide.
Connection cut
float64 position_error_mm   # distance between the two edge midpoints [mm]
float64 angle_error_deg     # deviation of the two edges from antiparallel [deg]
