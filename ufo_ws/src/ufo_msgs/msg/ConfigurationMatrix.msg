# The configuration matrix A-hat (eqn.dynamicmodel2) and the estimates it came from.
# Body frame = control module IMU frame (FLU); positions relative to the geometric centre of all N+1 IMUs.
std_msgs/Header header
uint32 num_rotors                  # N
float64[] matrix                   # 4 x N, row-major: rows are [1/m; I^-1 [r_y; -r_x; c]] in SI units
float64 mass                       # kg
float64[9] inertia                 # kg m^2, row-major 3x3, body frame, about the centre of mass
float64[] module_positions         # (N+1) x 3, m, row-major; module 0 = control module
float64[] module_rotations         # (N+1) x 9, row-major 3x3 each, module frame -> body frame
float64[] drag_torque_ratio        # N, m; c_i, sign set by the spin direction
float64[] max_thrust               # N, newtons
