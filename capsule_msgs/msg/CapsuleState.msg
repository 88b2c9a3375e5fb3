# One sample of the simulated capsule (paper Eq. 16-19), stamped with model time.
# SI units throughout. Names follow the paper: x_r = x_m - x_c, v_r = v_m - v_c.

# Operation modes of the paper's Table 3: index = 6*sigma + 2*delta + theta with
# sigma 0 Nck / 1 Ck1 / 2 Ck2, delta 0 Vc0 / 1 Vcp / 2 Vcn, theta 0 Ncb / 1 Cb.
uint8 MODE_NCK_VC0_NCB=0
uint8 MODE_NCK_VC0_CB=1
uint8 MODE_NCK_VCP_NCB=2
uint8 MODE_NCK_VCP_CB=3
uint8 MODE_NCK_VCN_NCB=4
uint8 MODE_NCK_VCN_CB=5
uint8 MODE_CK1_VC0_NCB=6
uint8 MODE_CK1_VC0_CB=7
uint8 MODE_CK1_VCP_NCB=8
uint8 MODE_CK1_VCP_CB=9
uint8 MODE_CK1_VCN_NCB=10
uint8 MODE_CK1_VCN_CB=11
uint8 MODE_CK2_VC0_NCB=12
uint8 MODE_CK2_VC0_CB=13
uint8 MODE_CK2_VCP_NCB=14
uint8 MODE_CK2_VCP_CB=15
uint8 MODE_CK2_VCN_NCB=16
uint8 MODE_CK2_VCN_CB=17

std_msgs/Header header    # stamp: model time of this sample; frame_id: "intestine"
uint64 seq                # sample index in the run, consecutive, 0 at (re)start

float64 x_m               # magnet position [m]
float64 v_m               # magnet velocity [m/s]
float64 x_c               # capsule position (head centre) [m], +x toward the fold
float64 v_c               # capsule velocity [m/s]
float64 x_r               # relative displacement x_m - x_c [m]
float64 v_r               # relative velocity v_m - v_c [m/s]

float64 f_e               # excitation force on the magnet, A sin(phase) [N]
float64 f_i               # interaction force magnet -> capsule, Eq. 17 [N]
float64 f_b               # fold resistance on the capsule, F_b or F_x [N]
float64 f_f               # Coulomb friction on the capsule, Eq. 18 [N]

float64 amplitude         # applied excitation amplitude A [N]
float64 frequency         # applied excitation frequency f [Hz]
float64 phase             # excitation phase, wrapped to [0, 2*pi) [rad]

uint8 mode                # Table 3 operation mode, MODE_* above
bool fold_contact         # capsule in contact with a fold (H_fold of Eq. 24)
