# The excitation a coil driver actually applied, as exact linear pieces (ExcitationPiece), in
# time order. A simulator with coil.driver = external integrates exactly these; a hardware
# driver reports its measured output here.
std_msgs/Header header     # stamp: end of the last piece
uint64 seq                 # 0, 1, 2, ... per driver from its first message
string driver              # implementation name, e.g. "sim", "serial_coil"
uint8 state                # CoilDriverStatus.STATE_* when the last piece ended
ExcitationPiece[] pieces
