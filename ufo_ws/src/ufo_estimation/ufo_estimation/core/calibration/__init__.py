"""IMU-based geometry calibration of a ufo platform (paper Section IV).

While the user turns the assembled platform by hand, every module's IMU records its angular
rate and specific force. From these we estimate the modules' rotations R_i (module i frame ->
body frame, body = module 0's frame), the IMU positions r_i relative to the geometric centre (GC)
of all M = N + 1 IMUs, and from those and the known module hardware (:class:`ModuleSpec`) the
mass, the inertia tensor and the 4 x N configuration matrix A.

Units: s, rad/s, m/s^2 (specific force, about +9.81 on the up axis at rest), m, kg, kg m^2.
Input arrays are indexed (sample k, module i, axis), each module in its own frame.

Measurement model (what real MPU9250-class IMUs read by a host do). Module i's sample stamped
t_ik measured the motion at t_ik - tau_i (a constant read delay relative to module 0, plus
jitter that stays noise), and reads
    w_i = (I + G_i) R_i^T w + g_i + noise,    a_i = (I + E_i) R_i^T f_i + b_i + noise,
with w the body rate, f_i = R^T (a_GC - g) + (w x w x + w_dot x) r_i the specific force at the
IMU (eqn.imu0), b_i, g_i constant biases (module frame), E_i = diag(e_i) and G_i per-axis
scale-factor errors. The paper's equations have none of tau_i, b_i, g_i, E_i, G_i.

Extensions over the paper (``CalibrationOptions``; :meth:`CalibrationOptions.paper` turns all
off and solves the paper's plain equations): (1) each module's time offset, estimated from the
gyros, shifts its stamps before resampling; (2) constant gyro and accelerometer biases, a
constant column in eqn.modulerationmatrix and eqn.imualgorithm; (3) accelerometer scale
factors and (3b) the averaged gyro rate's scale, solved jointly with the positions in
eqn.imualgorithm; (4) gaps split the recording into segments processed on their own.
Checks: every module's IMU before the solve (dead, stuck, NaN, implausible: ModuleFaultError
naming the module); after it, each module's accelerometer residual against the noise floor
estimated from the data (``CalibrationResult.fit_ratios``, judged by :func:`check_fit`).

The steps, one module each:
    recording.py      Recording, the input (shapes and units in its docstring)
    checks.py         input checks: the recording, each module's IMU, the excitation
    preprocessing.py  gaps, the uniform grid, per-module resampling, filters, derivatives
    estimators.py     the paper's equations (eqn.modulerationmatrix, eqn.imualgorithm), biases
    extensions.py     time offsets, accelerometer scale factors, the rate scale
    geometry.py       rotations, the payload polygon, mass, inertia, A (eqn.inertia_estimation0)
    fit.py            noise floors and the fit verdict (check_fit)
    solve.py          solve_calibration: the steps in order
    options.py, result.py, errors.py

Left: the accelerometers' common isotropic scale error (about sigma / sqrt(3 M)), which scales
the whole geometry and no relative measurement sees: up to about 1 mm for 2 % scale errors
(docs/calibration.md).
"""

from ufo_common.core.rigid_body import configuration_matrix, parallel_axis

from .checks import AXES, MAX_PLAUSIBLE_ACCEL_M_S2, MAX_PLAUSIBLE_RATE_RAD_S, MIN_IMUS
from .errors import (CalibrationInputError, InsufficientExcitationError, ModuleFaultError,
                     PoorFitError, SingularCalibrationError, module_name)
from .fit import MAX_FIT_RATIO, accel_noise_floors, check_fit
from .geometry import polygon_inertia, project_to_so3, skew
from .options import CalibrationOptions
from .preprocessing import central_derivative
from .recording import Recording
from .result import CalibrationResult
from .solve import solve_calibration

__all__ = [
    'AXES', 'MAX_FIT_RATIO', 'MAX_PLAUSIBLE_ACCEL_M_S2', 'MAX_PLAUSIBLE_RATE_RAD_S', 'MIN_IMUS',
    'CalibrationInputError', 'CalibrationOptions', 'CalibrationResult',
    'InsufficientExcitationError', 'ModuleFaultError', 'PoorFitError', 'Recording',
    'SingularCalibrationError', 'accel_noise_floors', 'central_derivative', 'check_fit',
    'configuration_matrix', 'module_name', 'parallel_axis', 'polygon_inertia', 'project_to_so3',
    'skew', 'solve_calibration',
]
