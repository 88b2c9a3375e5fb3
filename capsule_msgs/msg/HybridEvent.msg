# A located discontinuity of the hybrid model (impact, stick/slip, fold contact).

uint8 IMPACT_K1_BEGIN=0   # x_r reaches g_1 from below: front spring k1 engages
uint8 IMPACT_K1_END=1
uint8 IMPACT_K2_BEGIN=2   # x_r reaches -g_2 from above: back spring k2 engages
uint8 IMPACT_K2_END=3
uint8 STICK=4             # v_c reaches 0 with |F_i + F_b| < mu G (Eq. 18)
uint8 SLIP_FORWARD=5      # break-away from stick, F_i + F_b >= mu G
uint8 SLIP_BACKWARD=6     # break-away from stick, F_i + F_b <= -mu G
uint8 REVERSE=7           # v_c passes through 0 without sticking
uint8 FOLD_CONTACT_BEGIN=8
uint8 FOLD_CONTACT_END=9
uint8 FOLD_SEGMENT=10     # x_c crosses a breakpoint of the piecewise fold force (Eq. 15)

std_msgs/Header header    # stamp: located event time (model time)
uint64 seq                # event index in the run, consecutive
uint8 kind                # one of the constants above
float64 t                 # located event time [s] (full precision)
float64 x_c               # [m]
float64 v_c               # [m/s]
float64 x_r               # [m]
float64 v_r               # [m/s]
uint8 mode_before         # Table 3 mode just before the event
uint8 mode_after          # Table 3 mode just after the event
