# Status of a coil driver (simulated or hardware), published by the driver itself.
uint8 STATE_UNCONFIGURED=0
uint8 STATE_INACTIVE=1
uint8 STATE_ACTIVE=2
uint8 STATE_FAULT=3

std_msgs/Header header
uint64 seq                        # 0, 1, 2, ... per publisher from its first message
uint8 state                       # STATE_* above
string state_label                # "unconfigured" | "inactive" | "active" | "fault"
string driver                     # implementation name, e.g. "sim", "rl_coil"

float64 applied_amplitude         # A being applied now [N]
float64 applied_frequency         # f being applied now [Hz]
float64 target_amplitude          # A the driver is ramping toward [N]
float64 target_frequency          # f the driver is ramping toward [Hz]
float64 command_age               # time since the last accepted command [s]; -1 if none

float64 continuous_amplitude_limit  # A allowed indefinitely [N]
float64 peak_amplitude_limit        # A allowed for a limited time [N]
float64 boost_budget                # time left above the continuous limit [s]
float64 frequency_min               # [Hz]
float64 frequency_max               # [Hz]

uint32 commands_accepted
uint32 commands_refused
string last_refusal               # why the last refused command was refused
string fault_reason               # empty unless state == STATE_FAULT
