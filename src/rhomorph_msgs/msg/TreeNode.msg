# One module of the kinematic tree, as computed by the kinematics node.
uint16 module_id
bool is_root
uint16 parent_id            # parent module id (equal to module_id for the root)
uint8 parent_edge           # parent's physical edge this module hangs on (0 for the root)
uint8 e0_edge               # physical edge that is this module's tree edge E0 (E0 relabeling)
float64 theta               # measured folding angle θ [rad]
float64 sigma               # σ [rad]: interior angle between tree edges E0 and E3 (θ or π − θ)
bool theta_stale            # θ older than the stale timeout: the pose is computed from the last θ
geometry_msgs/Pose pose     # frame {O_i} (midpoint of E0, x along E0, y inward) in the base frame [m]
geometry_msgs/Point center  # module centre in the base frame [m]
geometry_msgs/Point[4] vertices  # V0..V3 (start of tree edges E0..E3) in the base frame [m]
