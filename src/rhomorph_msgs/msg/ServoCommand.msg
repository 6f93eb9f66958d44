# Drive a module's folding angle θ to a target; the driver closes the loop on the
# AS5600 reading (not on the servo position, which has cable slack).
std_msgs/Header header
uint8 MODE_TARGET=0         # drive θ to target_theta
uint8 MODE_HOLD=1           # stop where you are: the module holds the θ it measures when the
                            # command is applied (target_theta and max_speed are ignored);
                            # never a move to a stale target (protocol SERVO_HOLD, 0x13)
uint8 mode
float64 target_theta        # [rad], must lie in [45°, 135°] = [0.785398, 2.356194]
float64 max_speed           # θ speed limit [rad/s]; 0 = the module's default
