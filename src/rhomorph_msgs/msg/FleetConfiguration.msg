# The configuration of a fleet: its modules, latched connections and root.
# The root module's tree edge E0 (physical edge root_edge) is fixed on the base: its
# frame {O_0} is the base frame {O_b}.
std_msgs/Header header      # frame_id: base frame name (default "rhomorph_base")
ModuleState[] modules
Connection[] connections
uint16 root_module
uint8 root_edge             # physical edge of the root module on the base, 0..3
