"""Input checks of the calibration: the recording as a whole and each module's IMU (dead,
stuck, NaN, implausible), before any least squares, so a bad module is named rather than
making a solve singular."""

import numpy as np

from .errors import CalibrationInputError, InsufficientExcitationError, ModuleFaultError
from .options import CalibrationOptions
from .preprocessing import SamplingPlan, lowpass_trimmed
from .recording import Recording

AXES = ('x', 'y', 'z')
# A control module and 4 propelling modules: thrust and three independent torques.
MIN_IMUS = 5
# Beyond the full scale of any MEMS IMU (gyros reach +-4000 deg/s = 70 rad/s, high-g
# accelerometers +-200 g): such a reading is corrupted, not motion.
MAX_PLAUSIBLE_RATE_RAD_S = 100.0
MAX_PLAUSIBLE_ACCEL_M_S2 = 2000.0


def check_recording(recording: Recording, options: CalibrationOptions) -> None:
    """CalibrationInputError when ``recording`` cannot be calibrated with ``options``: fewer than
    MIN_IMUS modules or options.min_samples sets, a non-finite tick, a faulty module IMU
    (ModuleFaultError naming it: :func:`check_modules`), ticks or module stamps not strictly
    increasing (the message gives the index and module)."""
    stamps, gyro, module_stamps = recording.stamps, recording.gyro, recording.module_stamps
    if gyro.shape[1] < MIN_IMUS:
        raise CalibrationInputError(f'gyro: {gyro.shape[1]} IMUs; the calibration needs at '
                                    f'least {MIN_IMUS} (a control module and 4 propelling)')
    if stamps.size < options.min_samples:
        raise CalibrationInputError(f'stamps: {stamps.size} samples, fewer than '
                                    f'options.min_samples = {options.min_samples}')
    if not np.all(np.isfinite(stamps)):
        first = np.argwhere(~np.isfinite(stamps))[0]
        raise CalibrationInputError(f'stamps: non-finite value at index {tuple(first)}')
    check_modules(gyro, recording.accel, module_stamps, options.min_excitation_rad_s)
    for name, values in (('stamps', stamps[:, None]), ('module_stamps', module_stamps)):
        steps = np.diff(values, axis=0)
        if np.any(steps <= 0.0):
            k, i = np.argwhere(steps <= 0.0)[0]
            where = f'index {k + 1}' if name == 'stamps' else f'index {k + 1} of module {i}'
            raise CalibrationInputError(f'{name}: not strictly increasing at {where} '
                                        f'({values[k, i]!r} then {values[k + 1, i]!r})')


def check_modules(gyro: np.ndarray, accel: np.ndarray, module_stamps: np.ndarray,
                   min_excitation_rad_s: float) -> None:
    """ModuleFaultError naming the first module whose IMU cannot be calibrated.

    gyro, accel (K, M, 3), module_stamps (K, M). Per module: non-finite samples (a NaN IMU, or
    one missing from the sets), readings beyond any IMU's range (corrupted bytes), a gyro or
    accelerometer reading exactly zero or one constant
    value throughout (dead or stuck), a gyro that stays still while the others turn, and an
    accelerometer whose mean magnitude is far from the others' (about g for all of them: a
    hand-held platform's mean acceleration is small). Run before the solve so that a dead
    module is named instead of making the least squares singular, and so that a dead control
    module (the body-rate reference) is not reported as too little rotation.
    """
    count, num_imus, _ = gyro.shape
    sensors = (('gyro', gyro), ('accelerometer', accel))
    for i in range(num_imus):
        bad = {name: np.flatnonzero(~np.isfinite(values[:, i]).all(axis=-1)) for name, values in
               (*sensors, ('stamp', module_stamps[:, :, None]))}
        unusable = np.zeros(count, dtype=bool)
        for rows in bad.values():
            unusable[rows] = True
        if unusable.all():
            which = ', '.join(name for name, rows in bad.items() if rows.size)
            raise ModuleFaultError(i, f'no finite sample in any of the {count} sets ({which} '
                                      f'non-finite: a failed or missing IMU?)')
        for name, rows in bad.items():
            if rows.size:
                raise ModuleFaultError(i, f'non-finite {name} in {rows.size} of {count} sets '
                                          f'(first at set {rows[0]})')
    for name, values, limit, unit in (('gyro', gyro, MAX_PLAUSIBLE_RATE_RAD_S, 'rad/s'),
                                      ('accelerometer', accel, MAX_PLAUSIBLE_ACCEL_M_S2,
                                       'm/s^2')):
        beyond = np.argwhere(np.abs(values).max(axis=2) > limit)               # (n, [k, i])
        if beyond.size:
            k, i = beyond[np.argmin(beyond[:, 1])]
            raise ModuleFaultError(int(i), f'{name} reads {np.abs(values[k, i]).max():.3g} '
                                           f'{unit} in set {k}, beyond any IMU\'s range of '
                                           f'{limit:g} {unit} (a corrupted reading?)')
    # A still, noise-free (simulated) recording has every gyro at exactly zero and every
    # reading constant: a sensor is dead or stuck when it is so while another module's is not.
    # An accelerometer always reads gravity, so all zero is dead even if all modules do it.
    zero = {name: ~values.any(axis=(0, 2)) for name, values in sensors}            # (M,)
    flat = {name: ~np.ptp(values, axis=0).any(axis=1) for name, values in sensors}
    for i in range(num_imus):
        dead = [name for name, _ in sensors
                if zero[name][i] and (name == 'accelerometer' or not zero[name].all())]
        if dead:
            raise ModuleFaultError(i, f'{" and ".join(dead)} read{"" if len(dead) > 1 else "s"} '
                                      f'exactly zero in all {count} sets (a dead IMU?)')
        stuck = [name for name, _ in sensors if flat[name][i] and not flat[name].all()]
        if stuck:
            raise ModuleFaultError(i, f'{" and ".join(stuck)} read{"" if len(stuck) > 1 else "s"}'
                                      f' one constant value in all {count} sets (a stuck IMU?)')
    # Every gyro sees the same body rate in its own axes: the rotation-invariant spread
    # sqrt(sum of the axes' variances) is the same for all modules, up to scale errors.
    spread = np.sqrt(gyro.var(axis=0).sum(axis=1))                              # (M,)
    typical = float(np.median(spread))
    if typical >= min_excitation_rad_s:
        still = np.flatnonzero(spread < 0.1 * typical)
        if still.size:
            i = still[0]
            raise ModuleFaultError(i, f'gyro varies by {spread[i]:.3g} rad/s RMS while the '
                                      f'modules\' median is {typical:.3g} rad/s (a stuck or '
                                      f'disconnected gyro?)')
    magnitude = np.linalg.norm(accel, axis=2).mean(axis=0)                     # (M,)
    reference = float(np.median(magnitude))
    odd = np.flatnonzero((magnitude < 0.5 * reference) | (magnitude > 2.0 * reference))
    if odd.size:
        i = odd[0]
        raise ModuleFaultError(i, f'accelerometer reads {magnitude[i]:.3g} m/s^2 on average '
                                  f'where the modules\' median is {reference:.3g} m/s^2 '
                                  f'(a dead or mis-scaled accelerometer?)')


def check_kept_samples(plan: SamplingPlan, options: CalibrationOptions) -> None:
    """CalibrationInputError giving the kept duration and the numbers of segments and gaps when
    fewer than options.min_samples grid samples are left after splitting at gaps and trimming
    the filter transients."""
    kept_count, rate_hz, edge = plan.kept_count, plan.rate_hz, plan.edge
    if kept_count < options.min_samples:
        raise CalibrationInputError(
            f'stamps: {kept_count / rate_hz:.2f} s ({kept_count} samples at {rate_hz:.4g} Hz) '
            f'kept in {len(plan.kept_bounds)} of {len(plan.bounds)} segments split at '
            f'{len(plan.bounds) - 1} gaps longer than options.max_gap_s = {options.max_gap_s} s, '
            f'after trimming {edge / rate_hz:.3g} s of filter transient at both ends of each; '
            f'fewer than options.min_samples = {options.min_samples}')


def checked_excitation(gyro_segments, plan: SamplingPlan,
                       options: CalibrationOptions) -> np.ndarray:
    """(3,) rad/s: the RMS body rate per body axis of the resampled gyro segments (G_s, M, 3)
    (module 0's, low-passed); InsufficientExcitationError naming the axes below
    options.min_excitation_rad_s."""
    # Module 0's frame is the body frame and its time offset is 0 by definition, so its gyro
    # measures the body rate before any R_i or offset is known; refusing here keeps a
    # motionless recording away from singular least squares.
    excitation = np.sqrt((lowpass_trimmed(plan.gyro_sos, [gyro[:, 0] for gyro in gyro_segments],
                                          plan.edge) ** 2).mean(axis=0))
    weak = tuple(axis for axis, value in zip(AXES, excitation)
                 if value < options.min_excitation_rad_s)
    if weak:
        detail = ', '.join(f'{axis}: {excitation[AXES.index(axis)]:.3f} rad/s' for axis in weak)
        raise InsufficientExcitationError(
            f'insufficient rotation about the {"/".join(weak)} axis ({detail} RMS body rate, '
            f'need {options.min_excitation_rad_s} rad/s); turn the platform about every axis',
            weak, excitation)
    return excitation
