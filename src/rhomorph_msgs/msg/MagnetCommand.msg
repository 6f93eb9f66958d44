# Set the electromagnets of a module's four connectors (normally on: HOLD is unpowered).
std_msgs/Header header
uint8 KEEP=0                # leave this connector as it is
uint8 HOLD=1                # hold (de-energise the release coil)
uint8 RELEASE=2             # release (energise the coil, cancelling the permanent field)
uint8[4] edges              # per physical edge P0..P3: KEEP, HOLD or RELEASE
