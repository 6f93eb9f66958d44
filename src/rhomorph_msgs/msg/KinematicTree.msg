# The kinematic tree of a fleet from its root, with the cut loop connections.
std_msgs/Header header      # frame_id: base frame
TreeNode[] modules          # in breadth-first order from the root
Connection[] cut_connections
LoopResidual[] residuals    # one per cut connection, same order
