"""calibration: IMU-based estimate of the platform's configuration (paper Section IV).

Collects /ufo/imu_set between /ufo/calibration/start and /ufo/calibration/finish (reporting each
set taken on /ufo/calibration/progress: count, duration, RMS body rate per axis), then solves with
ufo_estimation.core.calibration (the same core the offline tool uses). On success it publishes the
A-hat on /ufo/config_matrix (transient local: late subscribers get it) and writes it to
``output_file``. A motion that did not excite all three axes is refused with the axis named and
nothing is published; so is a dead, stuck or NaN module IMU (named by its index, 0 = control
module) and a recording the rigid-body model does not fit (a module's accelerometer residual
above MAX_FIT_RATIO x its noise floor: the worst module is named; ``accept_poor_fit`` publishes
it anyway, with a warning). Every answer reports each module's residual / floor. An existing
``output_file`` is never overwritten unless ``overwrite`` is set. A window with no or too few
sets names the module that stopped them (silent, NaN, its samples dropped) from the
imu_aggregator's per-module counts on /diagnostics (the newest status, up to a second old, less
the one at /start); without an aggregator status it says only that no set came. ``modules_file``
and ``spin`` are checked at start-up: a bad one ends the node with one line naming the key.

With ``calibration_file`` set, a stored calibration is published at start-up instead (fly again
without re-calibrating).

Known model errors, for comparisons (ufo_estimation.core.model_error; 0 = none, the default):
``payload_guess_error`` scales the modules file's payload-mass guess by 1 + F before every solve;
``a_hat_error`` multiplies every entry of the solved A-hat by 1 + F or 1 - F (signs from
``a_hat_error_seed``, the run's seed) before it is published and written.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from ament_index_python.packages import get_package_share_directory
from rclpy.node import Node
from diagnostic_msgs.msg import DiagnosticArray
from std_srvs.srv import Trigger
from ufo_msgs.msg import CalibrationProgress, ConfigurationMatrix, ImuSet

from ufo_estimation.core.aggregator import (AGGREGATOR_STATUS_NAME, ImuAlignerError,
                                            missing_sets_error, module_counts_from_pairs)
from ufo_estimation.core.calibration import (
    CalibrationInputError,
    CalibrationOptions,
    InsufficientExcitationError,
    PoorFitError,
    Recording,
    check_fit,
    solve_calibration,
)
from ufo_estimation.core.model_error import (A_HAT_ERROR_MAX, PAYLOAD_GUESS_ERROR_HIGH,
                                             PAYLOAD_GUESS_ERROR_LOW, ModelError)
from ufo_estimation.core.calibration_io import (
    CalibrationFileExistsError,
    read_calibration,
    write_calibration,
)
from ufo_common.core.modules import ModuleSpecError, load_modules, parse_spin
from ufo_common.core.parameters import parameter
from ufo_common.core.stamps import stamp_seconds
from ufo_common.node_support import declare_config, log_at, run_node, watch_config
from ufo_common.qos import topic_qos
from ufo_common.topics import (CALIBRATION_FINISH, CALIBRATION_PROGRESS, CALIBRATION_START,
                               CONFIG_MATRIX, DEFAULT_NAMESPACE, DIAGNOSTICS, IMU_SET)

# Best effort matches every /diagnostics publisher; a lost status is harmless: only the newest
# counts, and the aggregator sends one a second.
DIAGNOSTICS_RELIABILITY = 'best_effort'


def config_matrix_msg(result, stamp) -> ConfigurationMatrix:
    """ConfigurationMatrix from a calibration result (computed or read from a file)."""
    msg = ConfigurationMatrix()
    msg.header.stamp = stamp
    msg.header.frame_id = 'base_link'
    msg.num_rotors = int(result.config_matrix.shape[1])
    msg.matrix = result.config_matrix.ravel().tolist()
    msg.mass = float(result.mass)
    msg.inertia = result.inertia.ravel().tolist()
    msg.module_positions = result.positions.ravel().tolist()
    msg.module_rotations = result.rotations.ravel().tolist()
    msg.drag_torque_ratio = result.drag_torque_ratios.tolist()
    msg.max_thrust = result.max_thrust.tolist()
    return msg


_OPTIONS = CalibrationOptions()


@dataclass(frozen=True)
class CalibrationNodeConfig:
    """The calibration node's parameters. Runtime changes: the solver settings and the output
    are taken while no calibration is being collected (refused between /start and /finish);
    modules_file, spin and calibration_file are read-only (read and checked at start-up)."""
    modules_file: str = parameter(
        '', read_only=True,
        description="MODULES.yaml: module masses, inertias, offsets, payload mass guess "
                    "(empty: the paper's modules, ufo_bringup/config/modules_paper.yaml)")
    spin: tuple = parameter(('',), read_only=True,
                            description="cw/ccw per propelling module 1..N (empty: the modules "
                                        "file's list)")
    output_file: str = parameter('calibration.yaml',
                                 description='where the calibration is written (YAML)')
    overwrite: bool = parameter(False, description='replace an existing output_file')
    calibration_file: str = parameter(
        '', read_only=True,
        description='publish this stored calibration at start-up instead of calibrating')
    gyro_lowpass_hz: float = parameter(
        _OPTIONS.gyro_lowpass_hz, unit='Hz', low=0.5, high=50.0,
        description='low-pass cut-off of gyros and accelerometers (the paper: 4)')
    min_excitation: float = parameter(
        _OPTIONS.min_excitation_rad_s, unit='rad/s', low=0.0, high=10.0,
        description='minimum RMS body rate about each axis, else the motion is refused')
    estimate_biases: bool = parameter(
        True, description="estimate IMU biases, accelerometer scale factors and time offsets "
                          "jointly (our extension; false = the paper's plain equations)")
    max_duration: float = parameter(600.0, unit='s', low=10.0, high=3600.0,
                                    description='longest calibration window kept (bounds memory)')
    accept_poor_fit: bool = parameter(
        False, description="publish and write a calibration the rigid-body model does not fit "
                           "(a module's accelerometer residual far above its noise floor), with "
                           "a warning; false: refuse it")
    a_hat_error: float = parameter(
        0.0, low=0.0, high=A_HAT_ERROR_MAX, read_only=True,
        description='fly with a known model error: every entry of the solved A-hat times 1 + F '
                    'or 1 - F (signs from a_hat_error_seed) before it is published; 0: none')
    a_hat_error_seed: int = parameter(
        0, low=0, high=2 ** 31 - 1, read_only=True,
        description="seed of a_hat_error's signs (the demo gives the run's seed)")
    # The range's ends are outside the allowed open interval (-1, 10): ModelError refuses them.
    payload_guess_error: float = parameter(
        0.0, low=PAYLOAD_GUESS_ERROR_LOW, high=PAYLOAD_GUESS_ERROR_HIGH, read_only=True,
        description="the modules file's payload-mass guess times 1 + F (-0.4: 40 % low), in "
                    "(-1, 10); 0: the guess as given")


class CalibrationNode(Node):

    def __init__(self, **kwargs):
        super().__init__('calibration', namespace=kwargs.pop('namespace', DEFAULT_NAMESPACE),
                         **kwargs)
        default_modules = str(Path(get_package_share_directory('ufo_bringup'))
                              / 'config' / 'modules_paper.yaml')
        config = declare_config(self, CalibrationNodeConfig)
        stored = config.calibration_file
        self._modules_file = config.modules_file or default_modules
        self._model_error = ModelError(config.a_hat_error, config.payload_guess_error,
                                       config.a_hat_error_seed)
        # Checked now, not at /finish: a typo must not cost a minute of hand motion.
        try:
            self._modules = self._model_error.modules(load_modules(self._modules_file))
        except ModuleSpecError as err:
            raise ModuleSpecError(f'modules_file {self._modules_file}: {err}') from None
        spin = [s for s in config.spin if s]
        for k, value in enumerate(spin):
            parse_spin(value, f'spin[{k}]')
        self._spin = [s.lower() for s in spin] or self._modules.spin
        if self._spin is None and not stored:
            raise ModuleSpecError(f'spin: not given and modules_file {self._modules_file} has '
                                  f'no spin list (one cw/ccw per propelling module 1..N)')
        self._take_settings(config)
        watch_config(self, CalibrationNodeConfig, self._reconfigure)

        self._collecting = False
        self._published_answer = None     # the message of the /finish that published, if any
        self._stamps, self._gyro, self._accel, self._module_stamps = [], [], [], []
        self._pub = self.create_publisher(ConfigurationMatrix, CONFIG_MATRIX.name,
                                          topic_qos(CONFIG_MATRIX))
        self._progress_pub = self.create_publisher(CalibrationProgress, CALIBRATION_PROGRESS.name,
                                                   topic_qos(CALIBRATION_PROGRESS))
        self._rate_square_sum = np.zeros(3)
        self._malformed_sets = 0
        # The imu_aggregator's newest per-module sample counts, and those at /start (None:
        # no status yet).
        self._module_counts = None
        self._window_start_counts = None
        self._set_sub = self.create_subscription(ImuSet, IMU_SET.name, self._on_set,
                                                 topic_qos(IMU_SET))
        self.create_subscription(DiagnosticArray, DIAGNOSTICS.name, self._on_diagnostics,
                                 topic_qos(DIAGNOSTICS, DIAGNOSTICS_RELIABILITY))
        self.create_service(Trigger, CALIBRATION_START.name, self._on_start)
        self.create_service(Trigger, CALIBRATION_FINISH.name, self._on_finish)
        if stored:
            self._publish_stored(Path(stored))

    def _take_settings(self, config: CalibrationNodeConfig) -> None:
        self._accept_poor_fit = config.accept_poor_fit
        self._output = Path(config.output_file)
        self._overwrite = config.overwrite
        self._options = (CalibrationOptions if config.estimate_biases
                         else CalibrationOptions.paper)(
            gyro_lowpass_hz=config.gyro_lowpass_hz,
            min_excitation_rad_s=config.min_excitation)
        self._max_duration = config.max_duration

    def _reconfigure(self, config: CalibrationNodeConfig, names: tuple):
        """A runtime parameter change: None when taken, else why not."""
        if self._collecting:
            return 'a calibration is being collected (change it before /start or after /finish)'
        self._take_settings(config)
        self.get_logger().info(f'parameters changed: {", ".join(names)}')
        return None

    def _publish_stored(self, path: Path) -> None:
        try:
            result = read_calibration(path)
        except (OSError, ValueError) as err:
            self.get_logger().error(f'calibration_file {path}: {err}; nothing published')
            return
        self._pub.publish(config_matrix_msg(result, self.get_clock().now().to_msg()))
        self.get_logger().info(f'published the stored calibration {path}')

    def _on_set(self, msg: ImuSet) -> None:
        if not self._collecting:
            return
        stamp = stamp_seconds(msg.header.stamp)
        if self._stamps and stamp - self._stamps[0] > self._max_duration:
            return
        num_imus = len(msg.stamps)
        if (len(msg.angular_velocity) != 3 * num_imus
                or len(msg.linear_acceleration) != 3 * num_imus
                or (self._stamps and num_imus != self._module_stamps[0].size)):
            self._malformed_sets += 1
            self.get_logger().warning(
                f'{self._set_sub.topic_name}: set of {num_imus} stamps, '
                f'{len(msg.angular_velocity)} rates, {len(msg.linear_acceleration)} accelerations '
                f'ignored (the window\'s sets have '
                f'{self._module_stamps[0].size if self._stamps else "?"} modules)',
                throttle_duration_sec=2.0)
            return
        self._stamps.append(stamp)
        self._module_stamps.append(np.array(msg.stamps))
        gyro = np.reshape(msg.angular_velocity, (-1, 3))
        self._gyro.append(gyro)
        self._accel.append(np.reshape(msg.linear_acceleration, (-1, 3)))
        self._rate_square_sum += gyro[0] ** 2
        progress = CalibrationProgress()
        progress.header.stamp = msg.header.stamp
        progress.header.frame_id = 'base_link'
        progress.sets = len(self._stamps)
        progress.duration = stamp - self._stamps[0]
        progress.angular_rate_rms = np.sqrt(self._rate_square_sum / len(self._stamps)).tolist()
        self._progress_pub.publish(progress)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name != AGGREGATOR_STATUS_NAME:
                continue
            try:
                self._module_counts = module_counts_from_pairs(
                    {pair.key: pair.value for pair in status.values})
            except ImuAlignerError as err:
                self.get_logger().warning(f'/diagnostics: {AGGREGATOR_STATUS_NAME} status '
                                          f'ignored: {err}', throttle_duration_sec=10.0)

    def _missing_sets_error(self):
        """The error naming the module that stopped the window's sets, or None (no aggregator
        status, or no module stands out)."""
        if self._module_counts is None:
            return None
        counts = self._module_counts
        if self._window_start_counts is not None and \
                len(self._window_start_counts) == len(counts):
            counts = [now.since(then) for now, then in zip(counts, self._window_start_counts)]
        return missing_sets_error(counts, f' ({len(self._stamps)} {self._set_sub.topic_name} '
                                          f'received during the window; sample counts from the '
                                          f'imu_aggregator on /diagnostics)')

    # A repeated /start or /finish (a client that lost the answer asks again: call_trigger)
    # answers what the first did and changes nothing: /start does not restart the window, a
    # /finish after one that published says so again (a failed one is tried again: its
    # parameters may have changed since).
    def _on_start(self, _request, response):
        if self._collecting:
            response.success, response.message = True, (
                f'already collecting {self._set_sub.topic_name} ({len(self._stamps)} sets)')
        elif self._output.exists() and not self._overwrite:
            response.success, response.message = False, (
                f'refused: {self._output} exists (set overwrite:=true or another output_file)')
        else:
            self._stamps, self._gyro, self._accel, self._module_stamps = [], [], [], []
            self._rate_square_sum = np.zeros(3)
            self._malformed_sets = 0
            self._window_start_counts = self._module_counts
            self._collecting = True
            self._published_answer = None
            response.success, response.message = True, (
                f'collecting {self._set_sub.topic_name}: turn the platform about all three axes')
        self.get_logger().info(f'start: {response.message}')
        return response

    def _on_finish(self, _request, response):
        if not self._collecting and self._published_answer is not None:
            response.success, response.message = True, f'already finished: {self._published_answer}'
            self.get_logger().info(f'finish: {response.message}')
            return response
        self._collecting = False
        response.success = False
        poor_fit = None
        try:
            if len(self._stamps) < self._options.min_samples:
                missing = self._missing_sets_error()
                if missing is not None:
                    raise missing
            if not self._stamps:
                raise CalibrationInputError(
                    f'no {self._set_sub.topic_name} received during the window '
                    f'({self._malformed_sets} malformed sets ignored); the aggregator makes a set '
                    f'only when every module 0..N sent a finite sample, so one silent or NaN '
                    f'module IMU stops them all '
                    f'(its drop counts are on /diagnostics)')
            recording = Recording(stamps=np.array(self._stamps), gyro=np.array(self._gyro),
                                  accel=np.array(self._accel),
                                  module_stamps=np.array(self._module_stamps))
            result = solve_calibration(recording, self._modules, self._spin, self._options)
            try:
                check_fit(result)
            except PoorFitError as err:
                if not self._accept_poor_fit:
                    raise
                poor_fit = err
            result = self._model_error.calibration(result)
            write_calibration(self._output, result, force=self._overwrite, metadata={
                'source': 'calibration node', 'sets': len(self._stamps),
                'fit_ratios': [round(float(ratio), 3) for ratio in result.fit_ratios],
                'poor_fit_accepted': poor_fit is not None,
                **({} if self._model_error.is_none else {
                    'a_hat_error': self._model_error.a_hat,
                    'payload_guess_error': self._model_error.payload_guess})})
        except PoorFitError as err:
            response.message = (f'refused, nothing published: {err} (accept_poor_fit:=true '
                                f'publishes it anyway)')
        except InsufficientExcitationError as err:
            response.message = f'refused, nothing published: {err}'
        except (CalibrationInputError, CalibrationFileExistsError) as err:
            response.message = f'failed, nothing published: {err}'
        else:
            self._pub.publish(config_matrix_msg(result, self.get_clock().now().to_msg()))
            response.success = True
            response.message = (f'{len(self._stamps)} sets ({result.kept_duration_s:.1f} s used '
                                f'in {result.segments} segment(s)): mass {result.mass:.3f} kg, '
                                f'{fit_summary(result)}, written to {self._output}')
        if poor_fit is not None:
            response.message = f'POOR FIT accepted (accept_poor_fit): {poor_fit}; ' \
                               f'{response.message}'
        if response.success:
            self._published_answer = response.message
        level = 'error' if not response.success else 'warning' if poor_fit else 'info'
        log_at(self.get_logger(), level, f'finish: {response.message}')
        return response


def fit_summary(result) -> str:
    """'fit: accelerometer residual / noise floor per module 1.0, 1.1, ... (worst: module 2)'."""
    ratios = result.fit_ratios
    return (f'fit: accelerometer residual / noise floor per module '
            f'{", ".join(f"{ratio:.2f}" for ratio in ratios)} (worst: module '
            f'{int(np.argmax(ratios))})')


def main(args=None):
    run_node('calibration', CalibrationNode, args)


if __name__ == '__main__':
    main()
