# State of the adaptive geometric controller (Section V of the paper), one per control step.
std_msgs/Header header
string mode                        # disarmed | armed | takeoff | hover | landing | failsafe
float64[4] s                       # composite error eqn.variables: [m/s, rad/s, rad/s, rad/s]
float64 v_s                        # s's / 2
float64[3] position_error          # P - P_d, world ENU, m
float64[3] velocity_error          # P' - P'_d, world ENU, m/s
float64 yaw_error                  # psi - psi_d, rad, wrapped to [-pi, pi]
float64[] a_hat                    # 4 x N, row-major, the current A-hat
float64[] thrust                   # N, newtons, the command of this step
float64 mocap_age                  # s since the newest mocap sample was taken
