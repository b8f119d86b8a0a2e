"""The adaptive geometric flight controller of the paper (Section V), ROS-free.

Frames and units: world ENU (z up, gravity [0, 0, -g]), body FLU (the control module's IMU axes),
R = [i_hat, j_hat, k_hat] world-from-body, omega = [w_x, w_y, w_z] body rad/s; SI units throughout.
The vehicle model is eqn.dynamicmodel2: [z'' + g; omega'] = A u, A (4, N), u (N,) rotor thrusts N.

Control law, per step (150 Hz):

1. Position error vector (eqn.variablee), with K3 = diag(1, 1, 0), K2 = diag(k, k, 0),
   K1 = diag(k k_d, k k_d, 1), K0 = diag(k k_p, k k_p, k_z):
       e = K3 (P''' - P_d''') + K2 (P'' - P_d'') + K1 (P' - P_d') + K0 (P - P_d) = K3 P''' - P_r,
   where the unmeasured derivatives come from the attitude (thrust/mass ~ g):
       P'' ~ g k_hat + g_vec (eqn.ddP_proj),  P''' ~ g (-w_x j_hat + w_y i_hat) (eqn.dddP_proj).
2. Composite error (eqn.variables, in the form eqn.s_simplified):
       s = [z', w_x, w_y, w_z] + h,
       h = [-z_d' + k_z (z - z_d), (P_r . j_hat) / g, -(P_r . i_hat) / g, k_psi wrap(psi - psi_d)],
   psi the ZYX yaw of R. s_1 = e . k_hat ~ e_z (m/s), s_2..s_4 are rad/s.
3. h_dot, the exact time derivative of h given R' = R omega_x (eqn.rotationmatrix), the setpoint
   up to snap and the two projections above (so it needs no omega'); then (eqn.controlinput)
       u = A_hat^T (A_hat A_hat^T)^-1 (g_v - h_dot - K s),  K = diag(k_z, k_phi, k_theta, k_psi),
   g_v = [g, 0, 0, 0]. Where that u leaves [min_thrust, max_thrust] the paper clips it; we
   allocate within the limits through A_hat's null space (core.allocation; ``allocation='clip'``
   flies the paper's clipping).
4. Adaptation (eqn.adaptivelaw, 25 Hz): A_hat' = Lambda s u^T, Lambda = diag(lambda_z, lambda_phi,
   lambda_theta, lambda_psi), integrated over the adaptation period with the mean of s u^T over the
   control steps since the previous update (u the applied thrust, within the limits), then
   projected onto a box around the calibrated A_hat (ADAPTATION_BOUND; our extension).

With A_hat = A, s' = A u - g_v + h_dot = -K s, and V = s^T s / 2 + tr(A~^T Lambda^-1 A~) / 2
(eqn.lyapunov) has V' = -s^T K s (eqn.lyapunov_stability).

5. Our extension, fast disturbance rejection (all off with its gains at 0: the paper's law, bit
   for bit). With A_hat != A the loop sees s' = -K s + d, d = (A - A_hat) u, and a sudden d (a
   rotor losing thrust, a payload) is left to the 25 Hz adaptation. Two corrections of the
   altitude and attitude rows (docs/actuator_faults.md compares them):
   - integral action, rate C = diag(integral_z, integral_attitude x 3), 1/s: the composite error
     becomes s_I = s + C sigma, sigma = int s dt (units [m, rad, rad, rad]); the law is the
     paper's with h -> h + C sigma (so h_dot -> h_dot + C s): u = A_hat^+ (g_v - h_dot - C s -
     K s_I), and the adaptation consumes s_I u^T. Then s_I' = -K s_I + A~ u: eqn.lyapunov with s_I
     for s holds as in the paper, and s = s_I - C sigma -> 0 with the poles -C and -K. A constant
     d leaves s_I = d / K, sigma = d / (K C), s = 0: the integrator takes d at once, the
     adaptation (driven by s_I) learns it into A_hat over seconds and sigma bleeds away.
   - a disturbance observer, bandwidth L = diag(observer_z, observer_attitude x 3), rad/s: d_hat
     = a first-order low-pass (L) of the measured [z'' + g, omega'] (differences of the velocity
     and body rate over one control period) minus A_hat u of the previous step; u = A_hat^+ (g_v -
     h_dot - K s - d_hat), and the adaptation consumes (s + d_hat / K) u^T, the error the loop
     would show without the observer, so A_hat still learns d.
   A horizontal push is not in these rows: it is an acceleration that eqn.ddP_proj (P'' ~ g k_hat
   + g_vec) misses, and the tilt answers it only through eqn.variablee. Its observer, bandwidth
   observer_xy rad/s, low-passes the measured P''_xy (the velocity's difference) minus g k_hat_xy
   into d_xy and adds it to that projection; the alternative, integral_xy 1/s, adds c_xy int (P -
   P_d) dt to K0 (P - P_d) (it removes the offset (f / m) / k_p, not the peak). The velocity is
   the position filter's, whose body x, y acceleration is low-passed in flight (FlightConfig
   lateral_force_time_constant_s, core.position_filter): unfiltered, the rotors' vibration on
   /ufo/imu reached d_xy and was most of the hover error under the hardware sim profile.
   Anti-windup: each row's correction (K C sigma, or d_hat) is bounded by disturbance_limit_z
   (m/s^2) / disturbance_limit_attitude (rad/s^2), d_xy and k k_p c_xy sigma_xy by
   disturbance_limit_xy (m/s^2); a row's integral does not integrate on a step whose bounded
   thrusts miss that row's command (per row: the allocation gives way yaw first, then the
   collective, so a vehicle that holds a rotor at full thrust keeps its attitude integral;
   sigma_xy on any saturated step; in the flight stack's failsafe landing, every row's on any
   saturated step, :meth:`freeze_integral_on_saturation`); all are
   zero and frozen until the vehicle has lifted LIFTOFF_HEIGHT above where the first
   step after :meth:`reset_disturbance_estimate` (the flight stack calls it on arming) found it,
   since a vehicle on the ground sees its ground reaction as a disturbance.

6. Our extension for a real vehicle (issue 9). On by default: tilt compensation, adaptation from
   lift-off, the weight found at lift-off (1.0 /s) and the attitude integral from the take-off
   command (they cut the take-off peaks 3-5x under the hardware profile and change no hover
   figure; docs/sim_profiles.md), and the normalised rates (23 N^2, platform A's: the scaled
   0.03-3 kg vehicles of docs/platforms.md converge within 15 s on 8 of 16 draws instead of 5);
   the ramp is off (0):
   - tilt compensation: eqn.dynamicmodel2 writes z'' + g = A_0 u, but the thrust acts along
     k_hat, so z'' + g = cos(tilt) (1/m) sum u; the altitude row's command (g - h_1' - k_z s_1,
     less its disturbance term) is divided by k_hat_z = cos(tilt) (floored at MIN_TILT_COSINE),
     the collective an SE(3) controller gets by projecting the desired force on k_hat.
   - adaptation from lift-off: on the ground s carries the ground reaction, and eqn.adaptivelaw
     would learn it into A_hat (a vehicle that sits on its skids while the take-off setpoint
     rises "sees" too little thrust effectiveness). The accumulated s u^T is discarded until the
     lift-off latch of item 5, then Lambda grows linearly to its value over adaptation_ramp_s.
   - normalised rates: A_hat' u = Lambda s |u|^2, so the adaptation's time constant scales with
     1 / |u_hover|^2 (~ N / (m g)^2): a 0.5 kg vehicle adapts 4 times slower than A with the same
     Lambda. With adaptation_reference_thrust_sq > 0, Lambda -> Lambda ref / |u_hover|^2 (u_hover
     the min-norm hover thrust of the calibrated A_hat): the same time constant on every vehicle.
     Each row's A_hat entries then change, relative to their size, at a rate that no longer
     depends on the mass either (|u_hover| ~ m g / sqrt(N), A_0 ~ 1 / m).
   - the weight found at lift-off: the calibration guesses the payload's mass, and a vehicle
     heavier than A_hat says sits on the ground while the take-off setpoint rises (the
     integrals are frozen there). While not airborne and the setpoint is more than
     LIFTOFF_HEIGHT above the ground, the altitude row's command is multiplied by kappa, which
     grows by liftoff_thrust_ramp per s (from liftoff_thrust_start < 1 at once, so that a
     wrong A-hat's torque grows gradually and the attitude integral takes it on the skids), up
     to full throttle (kappa = sum_i A_hat[0, i]
     T_max,i / g, at least MAX_WEIGHT_FACTOR: a vehicle stays on the ground only if its modules
     cannot lift it); at lift-off the collective that lifted is the weight: A_hat row 0 (1 / m)
     is divided by kappa (the adaptation's box of row 0 widened to take it: it is measured) and
     kappa returns to 1.
   - the attitude integral from the take-off command: a vehicle whose moment rows of A_hat are
     wrong (a payload's CM) tips on its skids as the thrust nears its weight, before lift-off
     unfreezes item 5's integral (0.3-0.7 m excursions on F under the hardware profile). With
     attitude_integral_from_takeoff the roll, pitch and yaw rows integrate from the first step
     (level on the ground, s is ~0 there and nothing winds up); the altitude row still waits.
     It takes the place of the paper's take-off trimming: eqn.trim1 (the A_hat update that would
     cancel the torque error, not measurable on the ground) solved by hand over the RC with
     eqn.trim2's sign steps; here the measured attitude error drives the correction instead.

7. Our extension for manoeuvres, rotor drag (issue 9; Faessler, Franchi and Scaramuzza 2018,
   "Differential flatness of quadrotor dynamics subject to rotor drag"). A rotor moving
   across its axis feels the H-force, so the vehicle flies P'' = g k_hat + g_vec - c_D v_perp,
   v_perp = v - (v . k_hat) k_hat the velocity across the rotor axes, c_D the mass-normalised
   drag coefficient, 1/s (D = diag(c_D, c_D, 0) in the body frame, Faessler's model with equal
   x and y coefficients). eqn.ddP_proj misses it; the observer of item 5 catches it one
   observer time constant late, and as a constant (its rate missing from eqn.dddP_proj). With
   rotor_drag > 0 the drag of the reference velocity, a_D = -c_D v_d,perp, is added to that
   projection like the observer's d_xy, and its rate -c_D a_d,perp to eqn.dddP_proj (the
   feed-forward of Faessler et al., no lag, no noise); the observer then estimates what is left.
   Nobody measures c_D on a user's platform: with rotor_drag_estimation_s > 0 (and the
   observer on) c_D is estimated online by a least-squares line, with intercept (wind, offsets),
   of the observer's whole horizontal disturbance (d_xy + the a_D applied) on -v_perp (measured),
   over an exponential window of that many seconds, updated only while the velocity varies
   (its variance above MIN_DRAG_EXCITATION), within [0, MAX_ROTOR_DRAG]; rotor_drag is then its
   initial value. Off by default (hover has no drag to learn); controller_trajectory.yaml
   estimates it over 3 s (docs/sim_profiles.md, "Manoeuvres": the 1 m/s circle 0.16 cm better
   with it alone, 0.07 cm on top of that file's stiffer position loop).

8. Our extension, the yaw gives way (issue 9; on by default, gains.yaw_error_limit = 0.5 rad, 0
   the paper's law). A vehicle whose rotors cannot hold its yaw (a 4-rotor draw whose 1 deg
   rotor tilts leave no zero yaw torque in hover: docs/platforms.md) turns steadily, the
   allocation giving yaw away first (core.allocation). With eqn.variables' wrapped yaw error
   its demand flips sign each time the heading passes psi_d +- 180 deg, the allocation's
   pinned rotor jumps to the other end of the yaw row, and a wrong A-hat turns that jump into a
   roll / pitch kick: 3-4 cm once per turn, and the adaptation never settles (0.06 kg seed 10
   converged at 49.7 s, 2 kg seed 7 never). As ArduPilot's AC_AttitudeControl limits its
   heading error to what its yaw acceleration can correct and moves the target with the
   vehicle, the setpoint slips here: |psi - (psi_d + slip)| stays within the limit, the error
   flown then holds at the limit (its rate 0), and the demand keeps one sign while the vehicle
   turns. The slip stays (the vehicle holds its new heading) until the next arming;
   ControlStep.yaw_error is still psi - psi_d. Only once the take-off has ended
   (:meth:`let_yaw_slip`): a vehicle crippled on the ground must keep its unmet yaw demand so
   that the take-off check stops it (takeoff_tip on A flipped at 11.3 s with the slip).

9. Our extension, a light vehicle's position loop is Froude-scaled (issue 9; on by default,
   gains.position_gain_reference_mass = 0.9775 kg, platform A's mass; 0 the paper's law). The
   gains of eqn.variablee are in acceleration units, so every size flies A's position poles,
   while the room's draught accelerates a small vehicle more (its rotor drag per m/s goes as
   L^-0.5). A vehicle whose calibrated mass m (from A-hat's thrust row) is below m_ref flies
   k, k_d times (m_ref / m)^(1/6) and k_p times (m_ref / m)^(1/3): its poles times L^-0.5,
   L = (m / m_ref)^(1/3), as Froude similarity scales time. Heavier vehicles keep the gains
   (slower poles made F worse; docs/platforms.md, "The lateral draught").
"""

import math
from dataclasses import dataclass, field, replace
from typing import Mapping, Union

import numpy as np
from ufo_common.core.arrays import checked_array, read_only_copy
from ufo_common.core.constants import GRAVITY
from ufo_common.core.parameters import parameter
from ufo_common.core.rotation import wrapped_angle

from ufo_control.core.allocation import ALLOCATIONS, bounded_thrusts
from ufo_control.core.trajectory import FlatOutput

GAIN_NAMES = ('k_d', 'k_p', 'k', 'k_z', 'k_phi', 'k_theta', 'k_psi',
              'lambda_z', 'lambda_phi', 'lambda_theta', 'lambda_psi',
              'integral_z', 'integral_attitude', 'observer_z', 'observer_attitude',
              'disturbance_limit_z', 'disturbance_limit_attitude',
              'integral_xy', 'observer_xy', 'disturbance_limit_xy')
# Our extension (module docstring, item 5): gains that may be 0 (0 switches the term off).
DISTURBANCE_GAIN_NAMES = GAIN_NAMES[11:]
# Item 6's switches that are on by default, off.
ITEM_6_OFF = {'tilt_compensation': False, 'adaptation_from_liftoff': False,
              'adaptation_reference_thrust_sq': 0.0, 'liftoff_thrust_ramp': 0.0,
              'attitude_integral_from_takeoff': False}
# Item 8 (the yaw gives way), off.
ITEM_8_OFF = {'yaw_error_limit': 0.0}
# The Froude-scaled position loop of a light vehicle (position_gain_reference_mass), off.
FROUDE_POSITION_OFF = {'position_gain_reference_mass': 0.0}
# Rotor drag (module docstring, item 7): the online estimate of c_D stays within
# [0, MAX_ROTOR_DRAG] 1/s and moves only while the velocity's variance over its window exceeds
# MIN_DRAG_EXCITATION (m/s)^2 (a hover says nothing about the drag).
ROTOR_DRAG_GAIN_NAMES = ('rotor_drag', 'rotor_drag_estimation_s')
MAX_ROTOR_DRAG = 2.0
MIN_DRAG_EXCITATION = 0.04

EXTENSION_OFF = {**{name: 0.0 for name in DISTURBANCE_GAIN_NAMES}, **ITEM_6_OFF,  # the paper's law
                 **ITEM_8_OFF, **FROUDE_POSITION_OFF,
                 **dict.fromkeys(ROTOR_DRAG_GAIN_NAMES, 0.0)}
GAIN_LIMIT = 1000.0     # upper bound of every gain parameter (a typo guard, not a stability one)


def _gain(default: float, description: str, unit: str = ''):
    """A ControllerGains field: the node parameter gains.<name>, in [0, GAIN_LIMIT]."""
    return parameter(default, description=description, unit=unit, low=0.0, high=GAIN_LIMIT)

# Our extension for a real vehicle (module docstring, item 6): optional in a mapping, each
# defaulting to the law without it.
OPTIONAL_GAIN_NAMES = ('tilt_compensation', 'adaptation_from_liftoff', 'adaptation_ramp_s',
                       'adaptation_reference_thrust_sq', 'liftoff_thrust_ramp',
                       'liftoff_thrust_start', 'attitude_integral_from_takeoff',
                       'yaw_error_limit', 'position_gain_reference_mass') + ROTOR_DRAG_GAIN_NAMES

# cond(A_hat A_hat^T) above this: the pseudo-inverse of eqn.controlinput amplifies rounding and
# model error into useless thrusts (a healthy platform of the paper is at ~1e3).
MAX_CONDITION_NUMBER = 1e8
# The adaptation keeps each A-hat entry within this fraction of its row's largest calibrated
# magnitude of the calibrated value (projection; the paper's law has none).
ADAPTATION_BOUND = 0.5

# Max deviation of R's columns from orthonormal (a quaternion-built R is exact to ~1e-15).
ROTATION_TOLERANCE = 1e-4

# cos^2(pitch) below this: the ZYX yaw and its rate are undefined (pitch within 0.06 deg of 90).
YAW_SINGULARITY = 1e-6

# m above the first control step's height after a reset: the vehicle is airborne and the
# disturbance terms start (on the ground the ground reaction would wind them up).
LIFTOFF_HEIGHT = 0.05
# cos(tilt) floor of the altitude row's tilt compensation (item 6): at 60 deg the thrust doubles
MIN_TILT_COSINE = 0.5
# The weight search at lift-off (item 6) multiplies the collective by at most this.
MAX_WEIGHT_FACTOR = 2.0
# N (per unit of an A_hat row's norm): a row's command missed by more is unmet (anti-windup)
UNMET_TOLERANCE = 1e-4
DEFAULT_CONTROL_PERIOD = 1.0 / 150.0   # s, the paper's IMU rate
NO_DISTURBANCE = read_only_copy((0.0, 0.0, 0.0, 0.0))   # ControlStep.disturbance with them off
NO_ROW_UNMET = np.zeros(4, dtype=bool)   # every row met (an unsaturated step)
NO_ROW_UNMET.setflags(write=False)
EVERY_ROW_UNMET = np.ones(4, dtype=bool)    # every integral held (freeze_integral_on_saturation)
EVERY_ROW_UNMET.setflags(write=False)


class ControllerInputError(ValueError):
    """A controller argument or input is malformed; the message names it."""


class SingularConfigurationError(ValueError):
    """A_hat A_hat^T is singular or ill-conditioned: eqn.controlinput has no usable solution."""


@dataclass(frozen=True)
class ControllerGains:
    """Gains of the paper's Table "Controller gains" (tab.parameters_tuning), and ours.

    The defaults are the gains we fly (the controller node's parameters ``gains.*``): the
    paper's hover gains with 3x its adaptation rates and the disturbance rejection below on;
    :meth:`hover` and :meth:`trajectory` are the paper's own (extension off).

    k_d, k_p, k: horizontal error dynamics of eqn.variablee (K1 = k k_d, K0 = k k_p), 1/s-ish;
    Routh-Hurwitz (e -> 0 implies P -> P_d) needs k > k_p / k_d.
    k_z: altitude gain, 1/s, used both in K0 = diag(.., .., k_z) and in K = diag(k_z, ...) (the
    paper writes the same symbol for both). k_phi, k_theta, k_psi: 1/s, the rest of K; k_psi is
    also the yaw-error gain of eqn.variables. lambda_*: the rates of Lambda (eqn.adaptivelaw).
    All finite; the k's > 0; the lambdas >= 0 (0 switches adaptation off on that row, as in the
    paper's no-adaptation flights). Invalid gains raise ControllerInputError naming them.

    Our extension (module docstring, item 5), each finite and >= 0, 0 = off (the paper's law):
    integral_z, integral_attitude: integral rates C, 1/s (altitude row; roll, pitch and yaw rows);
    observer_z, observer_attitude: disturbance-observer bandwidths L, rad/s;
    disturbance_limit_z (m/s^2), disturbance_limit_attitude (rad/s^2): the bound of each row's
    correction, > 0 where a rate or bandwidth of that row is. Horizontal: integral_xy, 1/s, the
    rate c_xy of an integral of the position error in K0 (K0 (P - P_d) + c_xy int (P - P_d)),
    below k_d - k_p / k (Routh-Hurwitz); observer_xy, rad/s, the bandwidth of an observer of the
    horizontal acceleration that eqn.ddP_proj misses (a push, wind); disturbance_limit_xy, m/s^2.

    Our extension for a real vehicle (module docstring, item 6; defaults: the law as before):
    tilt_compensation: the altitude row's command divided by cos(tilt) (thrust acts along the
    tilted body z); adaptation_from_liftoff: no adaptation until lift-off (LIFTOFF_HEIGHT);
    adaptation_ramp_s: then Lambda ramped from 0 to its value over this many s (0: at once);
    adaptation_reference_thrust_sq, N^2: when > 0, Lambda is scaled by this over |u_hover|^2
    of the calibrated A-hat, so the adaptation's speed does not depend on the vehicle's size
    (23: platform A's |u_hover|^2, on by default; ITEM_6_OFF: 0);
    liftoff_thrust_ramp, 1/s: when > 0, the weight found at lift-off (item 6), the collective
    starting at liftoff_thrust_start (0.1-1) of the guessed weight;
    attitude_integral_from_takeoff: the attitude rows' integral runs on the ground too (item 6).

    The yaw gives way (module docstring, item 8; on by default): yaw_error_limit, rad in
    [0, pi]: beyond it the yaw setpoint slips with the vehicle (0: the paper's wrapped error).

    position_gain_reference_mass, kg (module docstring, item 9; on by default: A's 0.9775; 0:
    off): a vehicle whose calibrated A-hat mass is below it flies k, k_d and k_p Froude-scaled
    to its size (the poles of eqn.variablee times L^-0.5).

    Rotor drag (module docstring, item 7; defaults: off): rotor_drag, 1/s: the mass-normalised
    drag coefficient c_D of the feed-forward (its initial value when estimated);
    rotor_drag_estimation_s, s: when > 0, c_D estimated online over a window this long (needs
    observer_xy > 0).
    """
    k_d: float = _gain(4.0, 'k_d: horizontal error dynamics, K1 = k k_d (eqn.variablee)')
    k_p: float = _gain(8.0, 'k_p: horizontal error dynamics, K0 = k k_p (eqn.variablee)')
    k: float = _gain(4.0, 'k: horizontal error dynamics, K2 = k; Routh-Hurwitz needs k > k_p / '
                     'k_d')
    k_z: float = _gain(2.0, 'k_z: altitude gain, in K0 and in K = diag(k_z, k_phi, ...)', '1/s')
    k_phi: float = _gain(9.0, 'k_phi: roll row of K', '1/s')
    k_theta: float = _gain(9.0, 'k_theta: pitch row of K', '1/s')
    k_psi: float = _gain(9.0, 'k_psi: yaw row of K, also the yaw-error gain of eqn.variables',
                         '1/s')
    # Adaptation (eqn.adaptivelaw): 3x the paper's hover values (hover(): 1.2e-2, 3.5e-2, 3.5e-2,
    # 3.5e-3); with them A-F converge within 15 s instead of 16-41 s at the same hover error
    # (docs/experiments.md flies both). 0 on every lambda: the paper's no-adaptation flights.
    lambda_z: float = _gain(3.6e-2, 'lambda_z: adaptation rate of A-hat\'s altitude row '
                            '(eqn.adaptivelaw; 0: none)')
    lambda_phi: float = _gain(1.05e-1, 'lambda_phi: adaptation rate of the roll row')
    lambda_theta: float = _gain(1.05e-1, 'lambda_theta: adaptation rate of the pitch row')
    lambda_psi: float = _gain(1.05e-2, 'lambda_psi: adaptation rate of the yaw row')
    # Fast disturbance rejection (module docstring, item 5; docs/actuator_faults.md); 0: off.
    integral_z: float = _gain(10.0, 'integral_z: integral rate C of the altitude row (0: off)',
                              '1/s')
    integral_attitude: float = _gain(25.0, 'integral_attitude: integral rate C of the roll, '
                                     'pitch and yaw rows (0: off)', '1/s')
    observer_z: float = _gain(0.0, 'observer_z: disturbance-observer bandwidth, altitude row '
                              '(0: off)', 'rad/s')
    observer_attitude: float = _gain(0.0, 'observer_attitude: disturbance-observer bandwidth, '
                                     'attitude rows (0: off)', 'rad/s')
    disturbance_limit_z: float = _gain(4.0, 'disturbance_limit_z: anti-windup bound of the '
                                       'altitude correction (a +30 % payload needs 2.3)',
                                       'm/s^2')
    # 80, not 40: a payload guessed 40 % low with A-hat 20 % off needs up to 66 on D's skids
    # before lift-off; at 40 the roll integral stopped there and D tipped 5 deg (23 cm)
    disturbance_limit_attitude: float = _gain(80.0, 'disturbance_limit_attitude: anti-windup '
                                              'bound of the attitude corrections (one module '
                                              'of A at 70 %: about 20)', 'rad/s^2')
    integral_xy: float = _gain(0.0, 'integral_xy: horizontal position-error integral rate, '
                               '< k_d - k_p / k (removes offsets only; 0: off)', '1/s')
    observer_xy: float = _gain(40.0, 'observer_xy: bandwidth of the horizontal acceleration '
                               'observer (0: off)', 'rad/s')
    disturbance_limit_xy: float = _gain(4.0, 'disturbance_limit_xy: bound of the horizontal '
                                        'corrections (a 2 N push on A: 2)', 'm/s^2')
    # Our extension for a real vehicle (module docstring, item 6).
    tilt_compensation: bool = parameter(
        True, description="tilt_compensation: the altitude row's command divided by cos(tilt) "
                           "(thrust acts along the tilted body z)")
    adaptation_from_liftoff: bool = parameter(
        True, description='adaptation_from_liftoff: no adaptation until lift-off')
    adaptation_ramp_s: float = _gain(0.0, 'adaptation_ramp_s: after lift-off, Lambda ramped from 0 '
                                     'to its value over this long (0: at once)', 's')
    # 23 N^2, platform A's |u_hover|^2: every vehicle adapts as A does with the plain Lambda (with
    # it a 0.03 kg one adapted ~900 times slower, a 3 kg one 6 times faster; docs/platforms.md)
    adaptation_reference_thrust_sq: float = _gain(
        23.0, "adaptation_reference_thrust_sq: when > 0, Lambda scaled by this over the calibrated "
             "A-hat's |u_hover|^2 (one config for light and heavy vehicles)", 'N^2')
    # 1.0 /s, not 0.3: with A-hat 20 % off and the payload guessed 40 % low the take-off peak of
    # A falls from 17 to 8 cm, F's from 20 to 9 cm; the hover is unchanged (docs/sim_profiles.md)
    liftoff_thrust_ramp: float = _gain(
        1.0, 'liftoff_thrust_ramp: when > 0, the collective grows by this fraction per s while '
             'the vehicle is still on the ground; the weight is taken at lift-off', '1/s')
    # 0.6, not 1: a torque error of A-hat then tips the vehicle on its skids gradually and the
    # attitude integral takes it at a smaller tilt (A-hat 20 % off, mass guess 40 % low: B seed
    # 3's take-off 10.0 -> 8.9 cm, A seed 3's 9.4 -> 8.8 cm; 0.3 is no better)
    liftoff_thrust_start: float = parameter(
        0.6, low=0.1, high=1.0,
        description='liftoff_thrust_start: with the weight search, the collective starts at this '
                    'fraction of the guessed weight and ramps (liftoff_thrust_ramp) to it at '
                    'once, past it while the setpoint is above the ground')
    attitude_integral_from_takeoff: bool = parameter(
        True, description="attitude_integral_from_takeoff: the roll, pitch and yaw integrals run "
                           "on the ground from the take-off command")
    # 0.5 rad: far beyond any yaw error of a vehicle that holds its yaw (A-F: < 0.05 rad), and
    # k_psi^2 0.5 = 40 rad/s^2 of demand, 4x A's yaw authority in hover
    yaw_error_limit: float = parameter(
        0.5, unit='rad', low=0.0, high=math.pi,
        description='yaw_error_limit: when > 0, the yaw setpoint slips so that |psi - psi_d| '
                    'stays within this (a vehicle that cannot hold its yaw turns without the '
                    'demand flipping at +-180 deg)')
    # Platform A's mass (0.9775 kg), the vehicle the paper's gains were tuned on: only lighter
    # vehicles fly faster poles (docs/platforms.md, "The lateral draught")
    position_gain_reference_mass: float = parameter(
        0.9775, unit='kg', low=0.0, high=GAIN_LIMIT,
        description='position_gain_reference_mass: when > 0 and the calibrated A-hat\'s mass m is '
                    'below it, the position loop is Froude-scaled to the vehicle: k and k_d times '
                    '(this / m)^(1/6), k_p times (this / m)^(1/3) (its poles times L^-0.5, L = '
                    '(m / this)^(1/3); 0: the gains as given)')

    # Rotor drag (module docstring, item 7); 0: off.
    rotor_drag: float = parameter(
        0.0, unit='1/s', low=0.0, high=MAX_ROTOR_DRAG,
        description='rotor_drag: mass-normalised rotor-drag coefficient c_D of the feed-forward '
                    '-c_D v_d,perp (the initial value when estimated; 0: none)')
    rotor_drag_estimation_s: float = parameter(
        0.0, unit='s', low=0.0, high=GAIN_LIMIT,
        description='rotor_drag_estimation_s: when > 0, c_D estimated online from the horizontal '
                    'observer over a window this long (needs observer_xy > 0)')

    def __post_init__(self):
        self._check_rotor_drag()
        for name in ('tilt_compensation', 'adaptation_from_liftoff',
                     'attitude_integral_from_takeoff'):
            if not isinstance(getattr(self, name), bool):
                raise ControllerInputError(f'gains.{name}: must be a bool, got '
                                           f'{getattr(self, name)!r}')
        self._check_non_negative(('adaptation_ramp_s', 'adaptation_reference_thrust_sq',
                                  'liftoff_thrust_ramp', 'yaw_error_limit',
                                  'position_gain_reference_mass'))
        if self.yaw_error_limit > math.pi:
            raise ControllerInputError(f'gains.yaw_error_limit: must be <= pi rad, got '
                                       f'{self.yaw_error_limit}')
        if not 0.0 < self.liftoff_thrust_start <= 1.0:
            raise ControllerInputError(f'gains.liftoff_thrust_start: must be in (0, 1], got '
                                       f'{self.liftoff_thrust_start!r}')
        for name in GAIN_NAMES:
            value = getattr(self, name)
            if isinstance(value, bool):
                raise ControllerInputError(f'gains.{name}: not a number: {value!r}')
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise ControllerInputError(f'gains.{name}: not a number: {value!r}') from None
            # A zero lambda is the paper's no-adaptation ablation; a zero k breaks the law.
            if name.startswith('lambda_') or name in DISTURBANCE_GAIN_NAMES:
                if not math.isfinite(number) or number < 0.0:
                    raise ControllerInputError(f'gains.{name}: must be finite and >= 0, '
                                               f'got {number}')
            elif not math.isfinite(number) or number <= 0.0:
                raise ControllerInputError(f'gains.{name}: must be finite and > 0, got {number}')
            object.__setattr__(self, name, number)
        if not self.k > self.k_p / self.k_d:
            raise ControllerInputError(
                f'gains.k, gains.k_p, gains.k_d: Routh-Hurwitz needs k > k_p / k_d, got '
                f'k = {self.k}, k_p / k_d = {self.k_p / self.k_d}')
        for row in ('z', 'attitude', 'xy'):
            active = [name for name in (f'integral_{row}', f'observer_{row}')
                      if getattr(self, name) > 0.0]
            if active and getattr(self, f'disturbance_limit_{row}') <= 0.0:
                raise ControllerInputError(
                    f'gains.disturbance_limit_{row}: must be > 0 with gains.{active[0]} > 0 '
                    f'(the anti-windup bound)')
        # eqn.variablee with the integral: s^4 + k s^3 + k k_d s^2 + k k_p s + k k_p c_xy;
        # Routh-Hurwitz: k k_d > k_p + k c_xy
        if not self.integral_xy < self.k_d - self.k_p / self.k:
            raise ControllerInputError(
                f'gains.integral_xy: Routh-Hurwitz needs integral_xy < k_d - k_p / k = '
                f'{self.k_d - self.k_p / self.k}, got {self.integral_xy}')

    def _check_non_negative(self, names) -> None:
        """Each of ``names`` a finite number >= 0 (not a bool), stored as a float."""
        for name in names:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value < 0.0:
                raise ControllerInputError(f'gains.{name}: must be finite and >= 0, got '
                                           f'{value!r}')
            object.__setattr__(self, name, float(value))

    def _check_rotor_drag(self) -> None:
        """Item 7's gains: finite, rotor_drag within [0, MAX_ROTOR_DRAG], the estimate only with
        the horizontal observer it regresses."""
        self._check_non_negative(ROTOR_DRAG_GAIN_NAMES)
        if self.rotor_drag > MAX_ROTOR_DRAG:
            raise ControllerInputError(f'gains.rotor_drag: must be <= {MAX_ROTOR_DRAG} 1/s, got '
                                       f'{self.rotor_drag}')
        if self.rotor_drag_estimation_s > 0.0 and not self.observer_xy > 0.0:
            raise ControllerInputError('gains.rotor_drag_estimation_s: > 0 needs gains.observer_xy '
                                       '> 0 (the estimate regresses its disturbance)')

    @classmethod
    def hover(cls) -> 'ControllerGains':
        """The paper's gains for the hovering flights (the paper's law: our extension off)."""
        return cls(k_d=4.0, k_p=8.0, k=4.0, k_z=2.0, k_phi=9.0, k_theta=9.0, k_psi=9.0,
                   lambda_z=1.2e-2, lambda_phi=3.5e-2, lambda_theta=3.5e-2, lambda_psi=3.5e-3,
                   **EXTENSION_OFF)

    @classmethod
    def from_mapping(cls, values: Mapping) -> 'ControllerGains':
        """Gains from a mapping with exactly the keys of GAIN_NAMES (e.g. ROS parameters), and
        any of OPTIONAL_GAIN_NAMES (the missing ones keep their defaults)."""
        if not isinstance(values, Mapping):
            raise ControllerInputError(f'gains: expected a mapping, got {type(values).__name__}')
        missing = [name for name in GAIN_NAMES if name not in values]
        unknown = sorted(str(key) for key in values
                         if key not in GAIN_NAMES and key not in OPTIONAL_GAIN_NAMES)
        if missing or unknown:
            raise ControllerInputError(
                f'gains: missing {missing}, unknown {unknown} (expected {list(GAIN_NAMES)})')
        return cls(**{name: values[name] for name in GAIN_NAMES + OPTIONAL_GAIN_NAMES
                      if name in values})


@dataclass(frozen=True)
class VehicleState:
    """The feedback of one control step.

    position (3,) m and velocity (3,) m/s of the reference point, world ENU; rotation (3, 3)
    world-from-body (columns i_hat, j_hat, k_hat; orthonormal, det +1, within ROTATION_TOLERANCE);
    angular_velocity (3,) rad/s, body FLU. Read-only copies; bad input raises ControllerInputError
    naming the field.
    """
    position: np.ndarray
    velocity: np.ndarray
    rotation: np.ndarray
    angular_velocity: np.ndarray

    def __post_init__(self):
        for name in ('position', 'velocity', 'angular_velocity'):
            object.__setattr__(self, name, checked_array(
                getattr(self, name), name, (3,), ControllerInputError, read_only=True))
        rotation = checked_array(self.rotation, 'rotation', (3, 3), ControllerInputError,
                                 read_only=True)
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation.ravel().tolist()
        det = (r00 * (r11 * r22 - r12 * r21) - r01 * (r10 * r22 - r12 * r20)
               + r02 * (r10 * r21 - r11 * r20))
        gram_error = max(
            abs(r00 * r00 + r10 * r10 + r20 * r20 - 1.0),
            abs(r01 * r01 + r11 * r11 + r21 * r21 - 1.0),
            abs(r02 * r02 + r12 * r12 + r22 * r22 - 1.0),
            abs(r00 * r01 + r10 * r11 + r20 * r21),
            abs(r00 * r02 + r10 * r12 + r20 * r22),
            abs(r01 * r02 + r11 * r12 + r21 * r22))
        if gram_error > ROTATION_TOLERANCE or abs(det - 1.0) > ROTATION_TOLERANCE:
            raise ControllerInputError(
                f'rotation: not a rotation matrix (|R^T R - I| = {gram_error:.2e}, '
                f'det = {det:.6f})')
        object.__setattr__(self, 'rotation', rotation)


@dataclass(frozen=True)
class ControlStep:
    """The result of one control step (read-only arrays).

    thrust (N,) N, the applied command, within [min_thrust, max_thrust];
    s (4,) [m/s, rad/s, rad/s, rad/s] (eqn.variables); h (4,) same units, h_dot (4,) their rates
    [m/s^2, rad/s^2, rad/s^2, rad/s^2] (eqn.s_simplified); e (3,) world ENU (eqn.variablee),
    x and y in m/s^3 (jerk-level, K3 = 1), z in m/s;
    v_s = s^T s / 2; yaw_error = psi - psi_d wrapped to [-pi, pi), rad; saturated: whether the
    pseudo-inverse's thrusts left the limits (and core.allocation redistributed them);
    disturbance (4,) [m/s^2, rad/s^2 x 3]: what the altitude and attitude rows' disturbance terms
    (module docstring, item 5) took off g_v - h_dot - K s this step (zeros with their gains at 0
    or on the ground; the horizontal terms act through h); unmet (4,) bool: the rows [collective,
    roll, pitch, yaw] whose command the bounded thrusts miss (:func:`unmet_rows`; all False on
    an unsaturated step).
    """
    thrust: np.ndarray
    s: np.ndarray
    h: np.ndarray
    h_dot: np.ndarray
    e: np.ndarray
    v_s: float
    yaw_error: float
    saturated: bool
    disturbance: np.ndarray = field(default_factory=lambda: NO_DISTURBANCE)
    unmet: np.ndarray = field(default_factory=lambda: NO_ROW_UNMET)



def unmet_rows(a_hat: np.ndarray, rhs: np.ndarray, thrust: np.ndarray) -> np.ndarray:
    """(4,) bool: the rows of ``a_hat`` (4, N) whose command ``rhs`` (4,) the bounded ``thrust``
    (N,) N misses by more than UNMET_TOLERANCE N times the row's norm (read-only)."""
    unmet = np.abs(a_hat @ thrust - rhs) > UNMET_TOLERANCE * np.linalg.norm(a_hat, axis=1)
    unmet.setflags(write=False)
    return unmet


def checked_pseudo_inverse(a_hat, num_rotors: int):
    """``a_hat`` (4, N) as a read-only array and its right pseudo-inverse A_hat^T (A_hat
    A_hat^T)^-1 (N, 4); ControllerInputError on a wrong shape or a non-finite entry,
    SingularConfigurationError when the rotors cannot produce thrust, roll, pitch and yaw
    independently (cond(A_hat A_hat^T) > MAX_CONDITION_NUMBER)."""
    a_hat = checked_array(a_hat, 'a_hat', (4, num_rotors), ControllerInputError, read_only=True)
    gram = a_hat @ a_hat.T
    condition = np.linalg.cond(gram)
    if not condition <= MAX_CONDITION_NUMBER:
        raise SingularConfigurationError(
            f'a_hat: cond(A_hat A_hat^T) = {condition:.3g} > {MAX_CONDITION_NUMBER:.0e}: the '
            'rotors cannot produce thrust, roll, pitch and yaw independently')
    return a_hat, np.linalg.solve(gram, a_hat).T.copy()

class ControlLawProperties:
    """What the flight stack reads of a control law (AdaptiveGeometricController,
    se3_controller.Se3Controller), from the law's _a_hat, _num_rotors, _max_thrust, _dt and
    _gravity."""

    @property
    def a_hat(self) -> np.ndarray:
        """A copy of the configuration matrix flown (ours: the current estimate), (4, N)."""
        return self._a_hat.copy()

    @property
    def num_rotors(self) -> int:
        return self._num_rotors

    @property
    def max_thrust(self) -> np.ndarray:
        """Each rotor's upper thrust limit, (N,) N (read-only)."""
        return self._max_thrust

    @property
    def control_period_s(self) -> float:
        """s between control steps (the disturbance terms integrate and difference over it)."""
        return self._dt

    @property
    def gravity(self) -> float:
        """g, m/s^2."""
        return self._gravity


def _froude_position_gains(gains: ControllerGains, a_hat) -> ControllerGains:
    """``gains`` with the position loop Froude-scaled (times L^-0.5, L = (m / m_ref)^(1/3))
    when gains.position_gain_reference_mass m_ref > 0 and the mass m (kg) of ``a_hat`` (4, N),
    1 / the mean of its first row, is below it. Why: the gains are in acceleration units, so a
    light vehicle flew the bandwidth tuned on A against a draught whose acceleration on it grows
    as L^-0.5 (docs/platforms.md, "The lateral draught"); only lighter vehicles: a faster loop
    tipped F (2.1 kg) out of the arena."""
    reference = gains.position_gain_reference_mass
    thrust_row = np.asarray(a_hat, dtype=float)[0]
    if not reference > 0.0 or not np.all(thrust_row > 0.0):
        return gains
    ratio = reference * float(thrust_row.mean())      # m_ref / m
    if not ratio > 1.0:
        return gains
    time = ratio ** (1.0 / 6.0)                       # L^-0.5
    return replace(gains, k=gains.k * time, k_d=gains.k_d * time, k_p=gains.k_p * time ** 2)


class AdaptiveGeometricController(ControlLawProperties):
    """The adaptive geometric controller, eqn.controlinput and eqn.adaptivelaw (module docstring).

    gains: ControllerGains. a_hat: (4, N) the initial configuration-matrix estimate, N >= 4, rows
    [1/m; I^-1 [r_y; -r_x; c]] (1/kg, 1/(kg m), 1/(kg m)) acting on thrusts in N. max_thrust: (N,)
    N, > 0. min_thrust: scalar or (N,) N, below max_thrust. gravity: g, m/s^2. control_period_s:
    s between control steps (the integral and the observer's differences use it). allocation:
    'ours' (core.allocation.allocate) or 'clip' (the paper), for a u out of range.

    Raises ControllerInputError naming a bad argument and SingularConfigurationError if
    cond(A_hat A_hat^T) > MAX_CONDITION_NUMBER.
    """

    def __init__(self, gains: ControllerGains, a_hat, max_thrust,
                 min_thrust: Union[float, np.ndarray] = 0.0, gravity: float = GRAVITY,
                 adaptation_bound: float = ADAPTATION_BOUND,
                 control_period_s: float = DEFAULT_CONTROL_PERIOD, allocation: str = 'ours'):
        if not isinstance(gains, ControllerGains):
            raise ControllerInputError(
                f'gains: expected ControllerGains, got {type(gains).__name__}')
        if allocation not in ALLOCATIONS:
            raise ControllerInputError(f'allocation: one of {ALLOCATIONS}, got {allocation!r}')
        self._allocation = allocation
        try:
            gravity = float(gravity)
        except (TypeError, ValueError):
            raise ControllerInputError(f'gravity: not a number: {gravity!r}') from None
        if not math.isfinite(gravity) or gravity <= 0.0:
            raise ControllerInputError(f'gravity: must be finite and > 0, got {gravity}')
        shape = np.shape(a_hat)
        if len(shape) != 2 or shape[0] != 4 or shape[1] < 4:
            raise ControllerInputError(f'a_hat: expected shape (4, N) with N >= 4, got {shape}')
        num_rotors = shape[1]
        self._max_thrust = checked_array(max_thrust, 'max_thrust', (num_rotors,),
                                         ControllerInputError, positive=True, read_only=True)
        self._min_thrust = checked_array(
            np.broadcast_to(min_thrust, (num_rotors,)) if np.ndim(min_thrust) == 0
            else min_thrust, 'min_thrust', (num_rotors,), ControllerInputError, read_only=True)
        if not (self._min_thrust < self._max_thrust).all():
            raise ControllerInputError(
                f'min_thrust: must be below max_thrust, got {self._min_thrust.tolist()}')
        gains = _froude_position_gains(gains, a_hat)
        self._gains = gains
        self._gravity = gravity
        self._lambda = np.array([[gains.lambda_z], [gains.lambda_phi], [gains.lambda_theta],
                                 [gains.lambda_psi]])
        self._num_rotors = num_rotors
        try:
            control_period_s = float(control_period_s)
        except (TypeError, ValueError):
            raise ControllerInputError(f'control_period_s: not a number: '
                                       f'{control_period_s!r}') from None
        if not math.isfinite(control_period_s) or control_period_s <= 0.0:
            raise ControllerInputError(f'control_period_s: must be finite and > 0, got '
                                       f'{control_period_s}')
        self._dt = control_period_s
        gain_k = np.array([gains.k_z, gains.k_phi, gains.k_theta, gains.k_psi])
        # item 5: C, L and the per-row bounds of the correction
        self._integral_rate = np.array([gains.integral_z] + [gains.integral_attitude] * 3)
        self._observer_gain = 1.0 - np.exp(-self._dt * np.array(
            [gains.observer_z] + [gains.observer_attitude] * 3))
        self._limit = np.array([gains.disturbance_limit_z]
                               + [gains.disturbance_limit_attitude] * 3)
        self._gain_k = gain_k
        self._integral_xy = gains.integral_xy
        self._observer_xy_gain = 1.0 - math.exp(-self._dt * gains.observer_xy)
        self._limit_xy = gains.disturbance_limit_xy
        self._with_horizontal = (gains.integral_xy > 0.0 or gains.observer_xy > 0.0
                                 or gains.rotor_drag > 0.0 or gains.rotor_drag_estimation_s > 0.0)
        # item 7: the drag feed-forward and the weight of one step in its estimate's window
        self._with_drag = gains.rotor_drag > 0.0 or gains.rotor_drag_estimation_s > 0.0
        self._drag_weight = (1.0 - math.exp(-self._dt / gains.rotor_drag_estimation_s)
                             if gains.rotor_drag_estimation_s > 0.0 else 0.0)
        self._sigma_xy_bound = (gains.disturbance_limit_xy / (gains.k * gains.k_p
                                                              * gains.integral_xy)
                                if gains.integral_xy > 0.0 else 0.0)
        self._with_integral = bool(self._integral_rate.any())
        self._with_observer = bool(self._observer_gain.any())
        # sigma is bounded so that |K C sigma| <= limit (rows without integral: 0)
        self._sigma_bound = np.divide(self._limit, gain_k * self._integral_rate,
                                      out=np.zeros(4), where=self._integral_rate > 0.0)
        self._integral_k = gain_k * self._integral_rate
        # item 6: the rows whose integral runs on the ground
        self._ground_rows = (np.array([0.0, 1.0, 1.0, 1.0])
                             if gains.attitude_integral_from_takeoff and self._with_integral
                             else None)
        self._install(a_hat)
        if gains.adaptation_reference_thrust_sq > 0.0:
            # item 6: the same adaptation time constant on every vehicle size
            hover = self._gravity * self._pseudo_inverse[:, 0]
            self._lambda = self._lambda * (gains.adaptation_reference_thrust_sq
                                           / float(hover @ hover))
        self._gated_adaptation = gains.adaptation_from_liftoff
        self._ramp_steps = gains.adaptation_ramp_s / self._dt
        self._weight_ramp = gains.liftoff_thrust_ramp * self._dt   # kappa per step
        # the search may go to full throttle: a payload over twice the guess still lifts
        self._max_weight_factor = max(MAX_WEIGHT_FACTOR, float(self._a_hat[0] @ self._max_thrust)
                                      / self._gravity)
        try:
            adaptation_bound = float(adaptation_bound)
        except (TypeError, ValueError):
            raise ControllerInputError(f'adaptation_bound: not a number: '
                                       f'{adaptation_bound!r}') from None
        if not math.isfinite(adaptation_bound) or adaptation_bound <= 0.0:
            raise ControllerInputError(f'adaptation_bound: must be finite and > 0, got '
                                       f'{adaptation_bound}')
        # Projection box of the adaptation: each entry within adaptation_bound times its row's
        # largest calibrated magnitude of the calibrated value (the A-hat it was built with).
        reach = adaptation_bound * np.abs(self._a_hat).max(axis=1, keepdims=True)
        self._a_hat_low = self._a_hat - reach
        self._a_hat_high = self._a_hat + reach
        # row 0 is 1 / m per rotor: it stays positive
        self._a_hat_low[0] = np.maximum(self._a_hat_low[0], 0.25 * self._a_hat[0])
        self.reset_accumulator()
        self.reset_disturbance_estimate()

    # --- configuration matrix -----------------------------------------------------------------
    def _install(self, a_hat: np.ndarray) -> None:
        """Validate ``a_hat`` (4, N) and precompute its right pseudo-inverse (N, 4)."""
        # eqn.controlinput: A_hat^T (A_hat A_hat^T)^-1, recomputed only when A_hat changes (25 Hz).
        self._a_hat, self._pseudo_inverse = checked_pseudo_inverse(a_hat, self._num_rotors)

    def reset_accumulator(self) -> None:
        """Forget the s u^T samples gathered since the last :meth:`adapt`."""
        self._su_sum = np.zeros((4, self._num_rotors))
        self._su_count = 0

    def reset_disturbance_estimate(self) -> None:
        """Zero the integral and the observer's estimate and wait for the next lift-off (module
        docstring, item 5): call on arming."""
        self._sigma = np.zeros(4)
        self._d_hat = np.zeros(4)
        self._yaw_slip = 0.0     # rad, item 8: the yaw setpoint's slip
        self._yaw_may_slip = False
        self._freeze_on_saturation = False
        self._ground_height = None
        self._airborne = False
        self._steps_airborne = 0
        # kappa of the weight search (item 6), from liftoff_thrust_start with the search on
        self._weight_factor = (self._gains.liftoff_thrust_start
                               if self._gains.liftoff_thrust_ramp > 0.0 else 1.0)
        self._previous = None    # (z' m/s, omega (3,) rad/s, A_hat u (4,)) of the last step
        self._sigma_xy = (0.0, 0.0)    # m s
        self._d_xy = (0.0, 0.0)        # m/s^2
        self._previous_xy = None       # (P'_x, P'_y m/s, g k_hat_x, g k_hat_y m/s^2) last step
        self._drag = self._gains.rotor_drag    # c_D, 1/s (item 7)
        self._drag_applied = (0.0, 0.0)        # a_D of the last step, m/s^2
        # the estimate's window means: v_perp (2) m/s, d (2) m/s^2, |v_perp|^2, d . v_perp
        self._drag_moments = (0.0,) * 6

    def freeze_integral_on_saturation(self) -> None:
        """From now until :meth:`reset_disturbance_estimate`, a saturated step holds every row's
        integral, not only the rows the thrusts miss (the flight stack's failsafe landing: its
        dead-reckoned position cannot see the ground, and at touchdown the collective gives way
        while the roll and pitch integrals would wind up on the ground's reaction: D tipped
        13 deg and slid 17 cm on its skids, docs/safety.md)."""
        self._freeze_on_saturation = True

    def let_yaw_slip(self) -> None:
        """From now until :meth:`reset_disturbance_estimate`, the yaw setpoint may slip (module
        docstring, item 8): the flight stack's call once the take-off has ended. In the take-off
        the wrapped error stays, so a vehicle crippled on the ground spins up against its yaw
        demand and the take-off check sees the unmet row (takeoff_tip on A, docs/faults.md)."""
        self._yaw_may_slip = True

    @property
    def integral(self) -> np.ndarray:
        """sigma = int s dt (4,) [m, rad, rad, rad] of the integral action (a copy)."""
        return self._sigma.copy()

    @property
    def disturbance_estimate(self) -> np.ndarray:
        """The observer's d_hat (4,) [m/s^2, rad/s^2 x 3] (a copy)."""
        return self._d_hat.copy()

    @property
    def rotor_drag_estimate(self) -> float:
        """c_D (item 7), 1/s: the feed-forward's coefficient (the estimate when estimated)."""
        return self._drag

    @property
    def airborne(self) -> bool:
        """Whether the disturbance terms run (lift-off seen since the last reset)."""
        return self._airborne

    def hover_thrust(self) -> np.ndarray:
        """Min-norm u (N,) N with A_hat u = g_v, clipped into the thrust range (eqn.trim0)."""
        return np.clip(self._gravity * self._pseudo_inverse[:, 0],
                       self._min_thrust, self._max_thrust)

    def adapt(self, dt: float) -> np.ndarray:
        """Integrate eqn.adaptivelaw over ``dt`` s with the mean s u^T since the last call.

        The law cancels the -s^T A_tilde u term of eqn.lyapunov_derivative.

        Returns the new A_hat (4, N). Without control steps since the last call there is nothing
        measured and A_hat is unchanged. If the update would make A_hat A_hat^T ill-conditioned,
        raises SingularConfigurationError and keeps the previous A_hat; the accumulator is reset
        either way (its samples are consumed).
        """
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise ControllerInputError(f'dt: not a number: {dt!r}') from None
        if not math.isfinite(dt) or dt <= 0.0:
            raise ControllerInputError(f'dt: must be finite and > 0, got {dt}')
        if self._su_count:
            mean_su = self._su_sum / self._su_count
            self.reset_accumulator()
            rate = self._lambda
            if self._gated_adaptation:
                # item 6: nothing learnt on the ground, then Lambda ramped in
                if not self._airborne:
                    return self.a_hat
                if self._steps_airborne < self._ramp_steps:
                    rate = rate * (self._steps_airborne / self._ramp_steps)
            # eqn.adaptivelaw, then our extension: the Euclidean projection onto the box around
            # the calibrated A-hat (a clip), so noise and unmodelled effects cannot drift A-hat
            # without bound; it does not increase eqn.lyapunov while the true A is in the box.
            self._install(np.clip(self._a_hat + dt * rate * mean_su, self._a_hat_low,
                                  self._a_hat_high))
        return self.a_hat

    # --- control step -------------------------------------------------------------------------
    def step(self, state: VehicleState, setpoint: FlatOutput) -> ControlStep:
        """One control step: thrusts (eqn.controlinput) and the terms they came from.

        state: VehicleState (world ENU / body FLU, SI); setpoint: FlatOutput (world ENU, up to
        snap). Records s u^T for :meth:`adapt`. Raises ControllerInputError naming a bad input.
        """
        if not isinstance(state, VehicleState):
            raise ControllerInputError(f'state: expected VehicleState, got {type(state).__name__}')
        if not isinstance(setpoint, FlatOutput):
            raise ControllerInputError(
                f'setpoint: expected FlatOutput, got {type(setpoint).__name__}')
        gains = self._gains
        g = self._gravity
        k, k_z, k_psi = gains.k, gains.k_z, gains.k_psi
        k_kd = k * gains.k_d
        k_kp = k * gains.k_p
        px, py, pz = state.position.tolist()
        vx, vy, vz = state.velocity.tolist()
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = state.rotation.ravel().tolist()
        wx, wy, wz = state.angular_velocity.tolist()
        pdx, pdy, pdz = setpoint.position.tolist()
        vdx, vdy, vdz = setpoint.velocity.tolist()
        adx, ady, adz = setpoint.acceleration.tolist()
        jdx, jdy, _ = setpoint.jerk.tolist()
        sdx, sdy, _ = setpoint.snap.tolist()

        # Errors in P, P', P'' (eqn.ddP_proj) and P''' (eqn.dddP_proj), world frame; K3 and K2
        # zero the z rows, so P''' and P'' errors are needed in x and y (and P'' in z for P_r').
        epx, epy, epz = px - pdx, py - pdy, pz - pdz
        evx, evy, evz = vx - vdx, vy - vdy, vz - vdz
        eax, eay, eaz = g * r02 - adx, g * r12 - ady, g * r22 - g - adz
        # P''' ~ g k_hat' = g (w_y i_hat - w_x j_hat)
        ejx = g * (wy * r00 - wx * r01) - jdx
        ejy = g * (wy * r10 - wx * r11) - jdy

        # eqn.variablee: P_r = K3 P_d''' - K2 (P'' - P_d'') - K1 (P' - P_d') - K0 (P - P_d)
        prx = jdx - k * eax - k_kd * evx - k_kp * epx
        pry = jdy - k * eay - k_kd * evy - k_kp * epy
        prz = -evz - k_z * epz
        # its time derivative (P'' and P''' by the same projections)
        dprx = sdx - k * ejx - k_kd * eax - k_kp * evx
        dpry = sdy - k * ejy - k_kd * eay - k_kp * evy
        dprz = -eaz - k_z * evz
        horizontal = self._with_horizontal and self._lift_off(pz)
        if horizontal:
            # item 5, horizontal: the observer's d_xy corrects eqn.ddP_proj (P'' = g k_hat +
            # g_vec + d_xy), the integral adds k k_p c_xy int (P - P_d) dt to K0 (P - P_d).
            dx, dy = self._d_xy
            ix, iy = (k_kp * self._integral_xy * self._sigma_xy[0],
                      k_kp * self._integral_xy * self._sigma_xy[1])
            eax, eay = eax + dx, eay + dy
            prx -= k * dx + ix
            pry -= k * dy + iy
            dprx -= k_kd * dx + k_kp * self._integral_xy * epx
            dpry -= k_kd * dy + k_kp * self._integral_xy * epy
            if self._with_drag:
                # item 7: -c_D v_d,perp in eqn.ddP_proj like d_xy, its rate in eqn.dddP_proj
                fx, fy, jx, jy = self._drag_feedforward(setpoint, r02, r12, r22)
                eax, eay, ejx, ejy = eax + fx, eay + fy, ejx + jx, ejy + jy
                prx -= k * fx
                pry -= k * fy
                dprx -= k_kd * fx + k * jx
                dpry -= k_kd * fy + k * jy
                self._drag_applied = (fx, fy)
        e = (jdx - prx + ejx, jdy - pry + ejy, -prz) if horizontal else (
            ejx + k * eax + k_kd * evx + k_kp * epx, ejy + k * eay + k_kd * evy + k_kp * epy,
            -prz)

        pr_i = prx * r00 + pry * r10 + prz * r20
        pr_j = prx * r01 + pry * r11 + prz * r21
        pr_k = prx * r02 + pry * r12 + prz * r22
        dpr_i = dprx * r00 + dpry * r10 + dprz * r20
        dpr_j = dprx * r01 + dpry * r11 + dprz * r21

        # ZYX yaw and its exact rate from R' = R omega_x: R00' = w_z R01 - w_y R02, etc.
        cos2_pitch = r00 * r00 + r10 * r10
        if cos2_pitch < YAW_SINGULARITY:
            raise ControllerInputError('state.rotation: pitch at +-90 deg, the ZYX yaw of '
                                       'eqn.variables is undefined')
        yaw = math.atan2(r10, r00)
        yaw_rate = (r00 * (wz * r11 - wy * r12) - r10 * (wz * r01 - wy * r02)) / cos2_pitch
        yaw_error = wrapped_angle(yaw - setpoint.yaw)
        flown_yaw_error, yaw_error_rate = self._slipped_yaw_error(yaw_error, yaw_rate
                                                                  - setpoint.yaw_rate)

        # eqn.s_simplified. The paper prints h_1 = z_d' + k_z (z - z_d), but s_1 = e . k_hat ~ e_z
        # = (z' - z_d') + k_z (z - z_d) gives h_1 = -z_d' + k_z (z - z_d): we use the derivation.
        h1 = -vdz + k_z * epz
        h2 = pr_j / g
        h3 = -pr_i / g
        h4 = k_psi * flown_yaw_error
        s1, s2, s3, s4 = vz + h1, wx + h2, wy + h3, wz + h4
        # h_dot with j_hat' = -w_z i_hat + w_x k_hat and i_hat' = w_z j_hat - w_y k_hat.
        h1_dot = -adz + k_z * evz
        h2_dot = (dpr_j + wx * pr_k - wz * pr_i) / g
        h3_dot = -(dpr_i + wz * pr_j - wy * pr_k) / g
        h4_dot = k_psi * yaw_error_rate

        # eqn.controlinput: u = A_hat^T (A_hat A_hat^T)^-1 (g_v - h_dot - K s)
        rhs = (g - h1_dot - k_z * s1, -h2_dot - gains.k_phi * s2,
               -h3_dot - gains.k_theta * s3, -h4_dot - k_psi * s4)
        rhs = np.array(rhs)
        s = read_only_copy((s1, s2, s3, s4))
        disturbance = self._disturbance_terms(state, pz, vz, s) if (
            self._with_integral or self._with_observer) else None
        if disturbance is not None:
            rhs = rhs - disturbance
        if self._gated_adaptation and self._lift_off(pz):
            self._steps_airborne += 1
        if self._weight_ramp > 0.0:
            rhs[0] *= self._weight_search(pz, pdz)
        if gains.tilt_compensation:
            # item 6: the collective along the tilted k_hat gives the vertical command
            rhs[0] /= max(r22, MIN_TILT_COSINE)
        unbounded = self._pseudo_inverse @ rhs
        if not np.isfinite(unbounded).all():
            raise ControllerInputError('state, setpoint: magnitudes so large that the thrust '
                                       'overflows (non-finite)')
        saturated = bool((unbounded < self._min_thrust).any()
                         or (unbounded > self._max_thrust).any())
        # Our extension: within the limits through the null space (core.allocation) where the
        # paper clips; identical to A_hat^+ rhs whenever that fits.
        thrust = (bounded_thrusts(self._allocation, self._a_hat, self._pseudo_inverse, rhs,
                                   self._min_thrust, self._max_thrust)
                  if saturated else unbounded)
        # eqn.adaptivelaw consumes the applied (bounded) thrust; with the disturbance terms, the
        # error they hide from s (s_I, or s + d_hat / K; module docstring, item 5).
        unmet = unmet_rows(self._a_hat, rhs, thrust) if saturated else NO_ROW_UNMET
        held = EVERY_ROW_UNMET if saturated and self._freeze_on_saturation else unmet
        adapted = s if disturbance is None else self._after_step(s, held, thrust, vz,
                                                                 state.angular_velocity)
        if horizontal:
            fx, fy = self._drag_applied
            if self._drag_weight > 0.0:
                self._update_drag_estimate(vx, vy, vz, r02, r12, r22)
            self._after_horizontal_step(saturated, vx, vy, g * r02 + fx, g * r12 + fy, epx,
                                        epy)
        self._su_sum += adapted[:, None] * thrust
        self._su_count += 1
        thrust.setflags(write=False)
        return ControlStep(
            thrust=thrust, s=s, h=read_only_copy((h1, h2, h3, h4)),
            h_dot=read_only_copy((h1_dot, h2_dot, h3_dot, h4_dot)), e=read_only_copy(e),
            v_s=0.5 * (s1 * s1 + s2 * s2 + s3 * s3 + s4 * s4), yaw_error=yaw_error,
            saturated=saturated,
            disturbance=NO_DISTURBANCE if disturbance is None else read_only_copy(disturbance),
            unmet=unmet)

    def _slipped_yaw_error(self, yaw_error: float, yaw_error_rate: float) -> tuple:
        """Item 8: (the yaw error flown, rad, and its rate, rad/s) from psi - psi_d wrapped
        (rad) and its rate (rad/s): beyond gains.yaw_error_limit the setpoint slips with the
        vehicle (the error then stays at the limit and does not change)."""
        limit = self._gains.yaw_error_limit
        if limit <= 0.0 or not self._yaw_may_slip:
            return yaw_error, yaw_error_rate
        flown = wrapped_angle(yaw_error - self._yaw_slip)
        if abs(flown) <= limit:
            return flown, yaw_error_rate
        clamped = math.copysign(limit, flown)
        self._yaw_slip = wrapped_angle(self._yaw_slip + flown - clamped)
        return clamped, 0.0

    # --- disturbance terms (module docstring, item 5) ------------------------------------------
    def _lift_off(self, z: float) -> bool:
        """Whether airborne: latched once ``z`` m is LIFTOFF_HEIGHT above the first step's."""
        if not self._airborne:
            if self._ground_height is None:
                self._ground_height = z
            self._airborne = z - self._ground_height > LIFTOFF_HEIGHT
        return self._airborne

    def _weight_search(self, z: float, z_d: float) -> float:
        """kappa (item 6) for this step at height ``z`` m with the setpoint at ``z_d`` m; at
        lift-off A_hat row 0 takes the weight found (from the next step on)."""
        kappa = self._weight_factor
        if self._lift_off(z):
            if kappa != 1.0:
                a_hat = self._a_hat.copy()
                a_hat[0] = np.minimum(a_hat[0] / kappa, self._a_hat_high[0])
                # the weight found is a measurement: the box of row 0 takes it
                self._a_hat_low[0] = np.minimum(self._a_hat_low[0], a_hat[0])
                self._install(a_hat)
                self._weight_factor = 1.0
            return kappa
        if kappa < 1.0 or z_d - self._ground_height > LIFTOFF_HEIGHT:
            self._weight_factor = min(kappa + self._weight_ramp, self._max_weight_factor)
        return self._weight_factor

    def _drag_feedforward(self, setpoint: FlatOutput, kx: float, ky: float,
                          kz: float) -> tuple:
        """Item 7: (a_D,x, a_D,y) m/s^2 = -c_D v_d,perp and its rate (x, y) m/s^3 = -c_D
        a_d,perp (k_hat's rotation neglected), v_d and a_d the setpoint's, perp across the body
        z axis k_hat = (kx, ky, kz) (world ENU)."""
        c = self._drag
        vx, vy, vz = setpoint.velocity.tolist()
        ax, ay, az = setpoint.acceleration.tolist()
        along_v = vx * kx + vy * ky + vz * kz
        along_a = ax * kx + ay * ky + az * kz
        return (-c * (vx - along_v * kx), -c * (vy - along_v * ky),
                -c * (ax - along_a * kx), -c * (ay - along_a * ky))

    def _update_drag_estimate(self, vx: float, vy: float, vz: float, kx: float, ky: float,
                              kz: float) -> None:
        """Item 7: one step of the windowed least-squares line of the horizontal disturbance
        d = d_xy + a_D (m/s^2, the observer's and the feed-forward's) on the measured
        velocity across k_hat, v_perp (m/s): d = -c_D v_perp + b; c_D updated while v_perp's
        variance exceeds MIN_DRAG_EXCITATION."""
        along = vx * kx + vy * ky + vz * kz
        sample = (vx - along * kx, vy - along * ky, self._d_xy[0] + self._drag_applied[0],
                  self._d_xy[1] + self._drag_applied[1])
        sample += (sample[0] ** 2 + sample[1] ** 2, sample[0] * sample[2] + sample[1] * sample[3])
        weight = self._drag_weight
        self._drag_moments = tuple(m + weight * (x - m)
                                   for m, x in zip(self._drag_moments, sample))
        mvx, mvy, mdx, mdy, mvv, mdv = self._drag_moments
        variance = mvv - mvx * mvx - mvy * mvy
        if variance > MIN_DRAG_EXCITATION:
            covariance = mdv - mdx * mvx - mdy * mvy
            self._drag = min(max(-covariance / variance, 0.0), MAX_ROTOR_DRAG)

    def _after_horizontal_step(self, saturated: bool, vx: float, vy: float, gx: float,
                               gy: float, epx: float, epy: float) -> None:
        """Horizontal terms after a step: d_xy (m/s^2) follows the measured P''_xy (velocity
        difference, m/s over the control period) minus the projection g k_hat_xy (gx, gy) of the
        previous step; sigma_xy (m s) integrates the position error (m), not when saturated."""
        # Python floats: two components, and the step's time budget is tens of us
        dt, limit, bound = self._dt, self._limit_xy, self._sigma_xy_bound
        if self._previous_xy is not None:
            pvx, pvy, pgx, pgy = self._previous_xy
            gain = self._observer_xy_gain
            self._d_xy = tuple(
                min(max(d + gain * ((v - pv) / dt - pg - d), -limit), limit)
                for d, v, pv, pg in zip(self._d_xy, (vx, vy), (pvx, pvy), (pgx, pgy)))
        self._previous_xy = (vx, vy, gx, gy)
        if self._integral_xy > 0.0 and not saturated:
            self._sigma_xy = tuple(min(max(sigma + dt * error, -bound), bound)
                                   for sigma, error in zip(self._sigma_xy, (epx, epy)))

    def _disturbance_terms(self, state: VehicleState, z: float, z_rate: float,
                           s: np.ndarray) -> np.ndarray:
        """The correction (4,) [m/s^2, rad/s^2 x 3] subtracted from g_v - h_dot - K s this
        step: C s + K C sigma (integral, so the law is the paper's in s_I) plus d_hat."""
        correction = np.zeros(4)
        if not self._lift_off(z):
            if self._ground_rows is not None:
                correction += self._ground_rows * (self._integral_rate * s
                                                   + self._integral_k * self._sigma)
            return correction
        if self._with_integral:
            correction += self._integral_rate * s + self._integral_k * self._sigma
        if self._with_observer:
            omega = state.angular_velocity
            if self._previous is not None:
                previous_rate, previous_omega, previous_a_u = self._previous
                measured = np.empty(4)
                measured[0] = (z_rate - previous_rate) / self._dt + self._gravity
                measured[1:] = (omega - previous_omega) / self._dt
                self._d_hat = np.minimum(np.maximum(
                    self._d_hat + self._observer_gain * (measured - previous_a_u - self._d_hat),
                    -self._limit), self._limit)
            correction += self._d_hat
        return correction

    def _after_step(self, s: np.ndarray, unmet: np.ndarray, thrust: np.ndarray, z_rate: float,
                    omega: np.ndarray) -> np.ndarray:
        """The terms' updates after a step, and the error eqn.adaptivelaw consumes with them on
        (s_I, or s + d_hat / K): sigma integrates s in the rows the thrust met (``unmet`` (4,)
        bool: anti-windup), the observer remembers z' m/s, omega rad/s and A_hat u of the
        applied thrust."""
        held = self._dt * ~unmet      # s, per row
        if not self._airborne:
            if self._ground_rows is None:
                return s
            self._sigma = np.minimum(np.maximum(
                self._sigma + self._ground_rows * held * s, -self._sigma_bound),
                self._sigma_bound)
            return s + self._ground_rows * self._integral_rate * self._sigma
        adapted = s
        if self._with_integral:
            adapted = s + self._integral_rate * self._sigma
            self._sigma = np.minimum(np.maximum(self._sigma + held * s, -self._sigma_bound),
                                     self._sigma_bound)
        if self._with_observer:
            adapted = adapted + self._d_hat / self._gain_k
            self._previous = (z_rate, omega, self._a_hat @ thrust)
        return adapted
