# Status of the fold-crossing controller.
uint8 PHASE_IDLE=0        # waiting for state and an active driver
uint8 PHASE_CRUISE=1      # flat-substrate excitation, best forward speed
uint8 PHASE_ENGAGED=2     # progress stalled or reversed: a fold is believed ahead
uint8 PHASE_CROSSING=3    # crossing excitation applied
uint8 PHASE_CROSSED=4     # the fold is behind the capsule; returning to cruise
uint8 PHASE_ABORTED=5     # gave up and backed off
uint8 PHASE_STALE=6       # state stream lost: commanding stopped

std_msgs/Header header
uint64 seq                    # 0, 1, 2, ... from the controller's first status
uint8 phase                   # PHASE_* above
string phase_label
float64 x_c                   # capsule position, progress along the intestine [m]
float64 v_avg                 # estimated average capsule velocity [m/s]
float64 fold_position         # where the controller believes the current fold is [m]; NaN if none
uint32 folds_crossed
float64 commanded_amplitude   # [N]
float64 commanded_frequency   # [Hz]
float64 time_in_phase         # [s]
float64 boost_time_used       # time commanded above the driver's continuous limit [s]
float64 crossing_probability  # the current kick's crossing probability from a probability map; NaN: none
float64 crossing_probability_lower  # lower end of its Wilson 95 % interval; NaN: none
string message                # human-readable reason for the current phase
