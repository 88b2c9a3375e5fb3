# Every integrator output sample over one stretch of model time, as parallel arrays.
# Sample i has sequence number first_seq + i and time t[i]; fields as in CapsuleState.

std_msgs/Header header    # stamp: model time of the first sample
uint64 batch_seq          # batch index in the run, consecutive, 0 at (re)start
uint64 first_seq          # sample index of t[0]; batches tile the sample sequence
float64 dt                # sample spacing [s]

float64[] t               # model time of each sample [s]
float64[] x_m             # [m]
float64[] v_m             # [m/s]
float64[] x_c             # [m]
float64[] v_c             # [m/s]
float64[] x_r             # [m]
float64[] v_r             # [m/s]
float64[] f_e             # [N]
float64[] f_i             # [N]
float64[] f_b             # [N]
float64[] f_f             # [N]
float64[] amplitude       # [N]
float64[] frequency       # [Hz]
float64[] phase           # [rad], wrapped to [0, 2*pi)
uint8[] mode              # Table 3 mode index, CapsuleState.MODE_*
bool[] fold_contact
