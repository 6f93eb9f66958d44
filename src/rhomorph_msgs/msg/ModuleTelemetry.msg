# Telemetry of one RhoMorph module, relayed by the radio gateway.
# Edges are the module's physical (factory) edges P0..P3, counterclockwise; θ is the
# interior angle between P0 and P3 as measured by the AS5600 encoder.
std_msgs/Header header      # stamp: driver node clock at reception; frame_id: "module_<id>"
uint16 module_id
uint32 sequence             # module telemetry sequence number (wraps at 2^32)
float64 theta               # folding angle θ [rad], calibrated from raw_count
uint16 raw_count            # raw AS5600 count, 0..4095 (12 bit, 4096 counts per turn)
int32 servo_position        # servo position [servo counts], multi-turn
float64 target_theta        # θ target being tracked [rad]; NaN when idle
bool target_reached         # |θ - target_theta| within the driver's tolerance

uint8 MAGNET_RELEASED=0
uint8 MAGNET_HOLDING=1
uint8[4] magnets            # electromagnet state per physical edge P0..P3 (normally on: HOLDING)

float32 battery_voltage     # [V], 12 V nominal lithium pack
LinkStats link

uint16 FAULT_NONE=0
uint16 FAULT_ENCODER=1      # AS5600 magnet not detected / out of range
uint16 FAULT_SERVO_STALL=2  # servo not moving while commanded
uint16 FAULT_LOW_BATTERY=4
uint16 FAULT_BROWNOUT=8     # the module reset since the last telemetry
uint16 FAULT_RADIO=16       # radio link degraded (losses above threshold)
uint16 FAULT_STALE=32       # no telemetry within the stale timeout (set by the driver)
uint16 FAULT_MAGNET=64      # magnet driver: coil current disagrees with the coils switched on
uint16 fault_flags          # bitwise OR of FAULT_*
