# The paper's modules (Table "Some important properties of the propelling and control modules"),
# in the MODULES.yaml format: what a user knows before calibrating. The sim builds its platforms
# from this same file (ufo_common.core.modules.load_modules).
#
# Frames: each module's frame is its IMU frame. A propelling module's x axis runs along its
# 16.5 cm structure from the mount on the payload (inboard) to the rotor (outboard); its IMU is
# directly below the rotor. cm_offset and mount_offset are from the IMU, in the module frame, m.
# The offsets are not in the paper; they were chosen so that the inertia of the paper's platforms
# (Table "The inertia tensor I of all prototypes") comes out of the CAD geometry (docs/platforms.md).
control_module:
  mass: 0.250                      # kg
  inertia:                         # kg m^2, about the module's own CM, module frame
    - [2.76e-4, -3.86e-7, -1.59e-5]
    - [-3.86e-7, 2.39e-4, -1.18e-5]
    - [-1.59e-5, -1.18e-5, 2.32e-4]
  cm_offset: [0.0, 0.0, 0.02]      # m, the module's CM from its IMU (the Pixfalcon)
propelling_module:
  mass: 0.130
  inertia:
    - [5.02e-5, -1.22e-7, 3.17e-5]
    - [-1.22e-7, 3.85e-4, 8.15e-8]
    - [3.17e-5, 8.15e-8, 3.86e-4]
  cm_offset: [-0.045, 0.0, -0.01]  # m: battery and structure inboard of the rotor
  mount_offset: [-0.115, 0.0, -0.02]  # m: where the module meets the payload (payload polygon vertex)
  drag_torque_ratio: 0.016         # |c_i|, m; the sign comes from the spin direction
  max_thrust: 6.5                  # N
payload:                           # the user's guess of the payload mass (the sim's truth is the
                                   # platform file's payload.mass): mass_guess (kg, e.g. weighed)
                                   # or, as the paper, the rule below
  mass_per_module: 0.050           # kg, m_n of eqn.mass_estimation: m_p = m_n N
