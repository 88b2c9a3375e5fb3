# The excitation F_e = A sin(phase), phase' = 2 pi f, asked of the coil driver.
# The driver applies it phase-continuously and within its own limits, or refuses it.
std_msgs/Header header    # stamp: time the command was issued (ROS time, sim time if used)
float64 amplitude         # A [N], >= 0
float64 frequency         # f [Hz], > 0
float64 ramp_time         # time to reach the new A and f linearly [s]; 0: driver's max slew
