# The excitation F_e = A sin(phase), phase' = 2 pi f, asked of the coil driver.
# The driver applies it phase-continuously and within its own limits, or refuses it.
std_msgs/Header header    # stamp: time the command was issued (ROS time, sim time if used)
uint64 seq                # 0, 1, 2, ... per publisher from its first message: gaps in a recording show loss
float64 amplitude         # A [N], >= 0
float64 frequency         # f [Hz], > 0
float64 ramp_time         # time to reach the new A and f linearly [s]; 0: driver's max slew
float64 start_phase -1.0  # [rad] in [0, 2 pi): the driver holds A until its phase reaches this, then ramps; < 0: at once
float64 burst_time 0.0    # [s] > 0: a burst: from the (synchronised) start of the ramp, hold this long, then back to A = 0; 0: hold until the next command
