# Drive a module's folding angle θ to a target; the driver closes the loop on the
# AS5600 reading (not on the servo position, which has cable slack).
std_msgs/Header header
float64 target_theta        # [rad], must lie in [45°, 135°] = [0.785398, 2.356194]
float64 max_speed           # θ speed limit [rad/s]; 0 = the module's default
