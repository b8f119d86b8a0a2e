"""The calibration's errors: unusable input (naming the argument or the module), a singular
least squares, too little rotation, and a fit the rigid-body model refuses."""

import numpy as np


class CalibrationInputError(ValueError):
    """The recording, the spin list or the options are unusable; the message names which."""


class ModuleFaultError(CalibrationInputError):
    """One module's IMU is unusable (dead, stuck, NaN, missing); ``module`` is its index as in
    /ufo/module_<i>/imu (0 = control module), the message names it and what is wrong."""

    def __init__(self, module: int, problem: str):
        super().__init__(f'{module_name(module)}: {problem}')
        self.module = module


class SingularCalibrationError(CalibrationInputError):
    """A least squares of the calibration had no unique solution (a degenerate recording the
    input checks did not catch); the message names the equation and, when known, the module."""


class PoorFitError(ValueError):
    """The rigid-body model (eqn.imualgorithm) does not fit the recording: some module's
    accelerometer residual is far above its noise floor (a loose or flexing mount, a wrong axis
    map, swapped modules, a faulty IMU model). ``module`` is the worst module, ``ratio`` its
    residual over its floor; ``result`` the calibration that was refused."""

    def __init__(self, message: str, module: int, ratio: float, result):
        super().__init__(message)
        self.module, self.ratio, self.result = module, ratio, result


def module_name(module: int) -> str:
    """'module 0 (control module)', 'module 3': the index as in /ufo/module_<i>/imu."""
    return 'module 0 (control module)' if module == 0 else f'module {module}'


class InsufficientExcitationError(ValueError):
    """The hand motion did not rotate the platform enough about every body axis.

    ``axes`` lists the axis names ('x', 'y', 'z') that fell short, ``excitation_rad_s`` (3,) is
    the measured RMS body rate per axis.
    """

    def __init__(self, message: str, axes: tuple, excitation_rad_s: np.ndarray):
        super().__init__(message)
        self.axes = axes
        self.excitation_rad_s = excitation_rad_s
