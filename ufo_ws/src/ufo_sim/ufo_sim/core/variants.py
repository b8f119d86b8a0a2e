"""The algorithms a run can fly (issue 9's ``--algorithm``), for the demo, the closed loop and
the experiments alike: what each changes in the flight config and the calibration options.

- 'ufo': ours, the settings as given (the shipped config files: unchanged bit for bit);
- 'paper': the paper's whole algorithm: its calibration equations (CalibrationOptions.paper()),
  its hover gains (ControllerGains.hover(); a helix flight keeps the trajectory file's gains,
  the paper's trajectory gains, with our disturbance rejection and rotor drag off and the
  paper's position loop),
  A-hat^+ v clipped instead of our allocation, and no position filter (position_source 'mocap':
  the paper's line fit through the delayed mocap, without latency compensation), the take-off
  on the clock (no take-off governor); its
  calibration is flown whatever its fit (the paper has no fit check, and its equations, without
  bias terms, leave the IMU biases in the residual);
- 'se3': our calibration with the SE(3) baseline (FlightConfig.algorithm 'se3').

The model errors (``--a-hat-error``, ``--payload-guess-error``) are
ufo_estimation.core.model_error's.
"""

from dataclasses import dataclass, replace

from ufo_control.core.controller import EXTENSION_OFF, ControllerGains
from ufo_control.core.flight import FlightConfig
from ufo_common.core.parameters import parameter_table
from ufo_estimation.core.calibration import CalibrationOptions

ALGORITHM_NAMES = ('ufo', 'paper', 'se3')
# Lambda's four rates: all 0 in ours (the Lambda = 0 ablation) stays so in the paper's.
ADAPTATION_RATES = ('lambda_z', 'lambda_phi', 'lambda_theta', 'lambda_psi')
# The paper's position loop (its trajectory flights fly its hover values; ours are stiffer there)
PAPER_POSITION_GAINS = {name: getattr(ControllerGains.hover(), name)
                        for name in ('k', 'k_d', 'k_p')}
DEFAULT_ALGORITHM = 'ufo'


class AlgorithmError(ValueError):
    """An unknown algorithm name."""


@dataclass(frozen=True)
class AlgorithmSettings:
    """What one algorithm flies: flight_config (FlightConfig), calibration_options
    (CalibrationOptions), accept_poor_fit: fly a calibration that check_fit refuses."""
    flight_config: FlightConfig
    calibration_options: CalibrationOptions
    accept_poor_fit: bool = False


def check_algorithm(name: str) -> str:
    """``name`` if one of ALGORITHM_NAMES, else AlgorithmError naming them."""
    if name not in ALGORITHM_NAMES:
        raise AlgorithmError(f'algorithm: one of {", ".join(ALGORITHM_NAMES)}, got {name!r}')
    return name


def algorithm_settings(name: str, flight_config: FlightConfig,
                       calibration_options: CalibrationOptions) -> AlgorithmSettings:
    """The settings of algorithm ``name`` (module docstring) from ours (``flight_config``, e.g.
    the shipped controller.yaml's, and ``calibration_options``): 'ufo' returns them as given;
    the others change only what makes them that algorithm (mission, rates and supervisor stay)."""
    check_algorithm(name)
    if name == 'se3':
        return AlgorithmSettings(replace(flight_config, algorithm='se3'), calibration_options)
    if name == 'paper':
        gains = (ControllerGains.hover() if flight_config.helix is None
                 else replace(flight_config.gains, **EXTENSION_OFF, **PAPER_POSITION_GAINS))
        if not any(getattr(flight_config.gains, rate) for rate in ADAPTATION_RATES):
            gains = replace(gains, **{rate: 0.0 for rate in ADAPTATION_RATES})  # the ablation
        # the paper's take-off runs on the clock: no take-off governor (ours, FlightStack)
        flight_config = replace(
            flight_config, algorithm='ufo', allocation='clip', position_source='mocap',
            mocap_latency_compensation=False, gains=gains, takeoff_wait_error_m=0.0)
        calibration_options = CalibrationOptions.paper(
            gyro_lowpass_hz=calibration_options.gyro_lowpass_hz,
            min_excitation_rad_s=calibration_options.min_excitation_rad_s)
        return AlgorithmSettings(flight_config, calibration_options, accept_poor_fit=True)
    return AlgorithmSettings(flight_config, calibration_options)


def changed_parameters(config, base) -> dict:
    """The node parameters (full name: value) in which ``config`` differs from ``base`` (two
    instances of one config dataclass): what a node started from ``base``'s parameters needs to
    fly ``config``."""
    base_values = {row.name: row.default for row in parameter_table(base)}
    return {row.name: row.default for row in parameter_table(config)
            if base_values.get(row.name) != row.default}
