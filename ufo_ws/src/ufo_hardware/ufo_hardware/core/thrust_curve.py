"""A propelling module's thrust curve: thrust (N) against the normalized actuator command u in
[0, 1] that the MAVLink bridge sends (SET_ACTUATOR_CONTROL_TARGET; the flight controller's
pass-through mixer maps u = 0 -> PWM_MIN, u = 1 -> PWM_MAX linearly, see docs/mavlink_bridge.md).

The curve is a polynomial T(u) = sum_k c_k u^k fitted by least squares to load-cell points
(u_j, T_j), then validated: an RMS residual within the file's ``max_residual`` and strictly
increasing on [u_floor, 1], u_floor the fit's minimum, which may lie above 0 only by a dip of at
most ``max_residual`` below T(0) (a fit through an ESC's dead band); otherwise a thrust would
have no unique command. The bridge needs the inverse, u(T): a thrust <= 0 is the command 0 (motor
stopped), any other is inverted on [u_floor, 1] through a dense table refined by Newton steps on
the polynomial (exact to ~1e-12).

File format (YAML)::

    thrust_curve:
      measured: false          # true once the points come from your own load cell
      source: "..."            # how the points were obtained
      degree: 2                # polynomial degree, 1..4
      max_residual: 0.05       # N, largest accepted RMS residual of the fit
      points:                  # [command u (0..1), thrust N], at least degree + 2 points
        - [0.0, 0.0]
        - ...
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Union

import numpy as np
from ufo_common.core.arrays import checked_array, freeze_array_fields
from ufo_common.core.yaml_files import load_yaml

_TABLE_SIZE = 4097
_NEWTON_STEPS = 4


class ThrustCurveError(ValueError):
    """A thrust-curve file or argument that cannot give a unique command for each thrust."""


@dataclass(frozen=True)
class ThrustCurve:
    """Fitted thrust curve of one propelling module.

    coefficients: (degree + 1,) c_0..c_d, N, of T(u) = sum c_k u^k, u the normalized command.
    points: (K, 2) the measured [u, T (N)] pairs the fit came from. rms_residual: N.
    measured: whether the points are a measurement (false: an assumed model). source: text.
    """

    coefficients: np.ndarray
    points: np.ndarray
    rms_residual: float
    measured: bool
    source: str

    def __post_init__(self):
        freeze_array_fields(self)
        full = self.thrust(np.linspace(0.0, 1.0, _TABLE_SIZE))
        grid = np.linspace(np.argmin(full) / (_TABLE_SIZE - 1), 1.0, _TABLE_SIZE)
        object.__setattr__(self, '_grid', grid)
        object.__setattr__(self, '_table', self.thrust(grid))
        object.__setattr__(self, '_derivative', np.polynomial.polynomial.polyder(
            self.coefficients))

    @property
    def min_thrust(self) -> float:
        """T(u_floor), N: the least thrust of the curve (about 0 for a fit through the origin)."""
        return float(self._table[0])

    @property
    def max_thrust(self) -> float:
        """T(1), N: the thrust at full command."""
        return float(self._table[-1])

    def thrust(self, command) -> np.ndarray:
        """T(u), N, of commands u (any shape, unitless, not clipped)."""
        return np.polynomial.polynomial.polyval(np.asarray(command, dtype=float),
                                                self.coefficients)

    def command(self, thrust) -> np.ndarray:
        """Normalized commands u in [0, 1] (same shape as ``thrust``) giving thrusts (N).

        Thrusts <= 0 give 0 (motor stopped), others below the curve's least thrust give u_floor
        and above T(1) give 1 (see :meth:`saturated`). Raises ThrustCurveError for a non-finite
        thrust: the caller must drop such a command.
        """
        t = np.asarray(thrust, dtype=float)
        if not np.all(np.isfinite(t)):
            raise ThrustCurveError(f'thrust: must be finite, got {t.tolist()}')
        clipped = np.clip(t, self._table[0], self._table[-1])
        u = np.interp(clipped, self._table, self._grid)
        for _ in range(_NEWTON_STEPS):
            slope = np.polynomial.polynomial.polyval(u, self._derivative)
            error = self.thrust(u) - clipped
            step = np.divide(error, slope, out=np.zeros_like(u), where=slope > 1e-9)
            u = np.clip(u - step, self._grid[0], 1.0)
        return np.where(t <= 0.0, 0.0, u)

    def saturated(self, thrust) -> int:
        """How many of ``thrust`` (N, finite) are negative or above T(1) (clipped by command)."""
        t = np.asarray(thrust, dtype=float)
        return int(np.count_nonzero((t < 0.0) | (t > self._table[-1] + 1e-9)))


def fit_thrust_curve(points, degree: int, max_residual: float, *, measured: bool = True,
                     source: str = '') -> ThrustCurve:
    """Least-squares polynomial fit of load-cell points, validated.

    points: (K, 2) [command u in [0, 1], thrust N >= 0], K >= degree + 2, u strictly increasing.
    degree: 1..4. max_residual: N, the largest RMS residual accepted (> 0).
    Raises ThrustCurveError naming the argument: too few points, commands outside [0, 1] or not
    increasing, negative thrusts, a fit that is not strictly increasing on [0, 1] or that misses
    the points by more than ``max_residual``.
    """
    if not isinstance(degree, int) or isinstance(degree, bool) or not 1 <= degree <= 4:
        raise ThrustCurveError(f'degree: an integer in 1..4, got {degree!r}')
    residual_limit = float(checked_array(max_residual, 'max_residual', (), ThrustCurveError,
                                         positive=True))
    array = np.asarray(points, dtype=float) if _is_numeric(points) else None
    if array is None or array.ndim != 2 or array.shape[1] != 2:
        raise ThrustCurveError(f'points: expected a list of [command, thrust] pairs, got '
                               f'{points!r}')
    array = checked_array(array, 'points', array.shape, ThrustCurveError)
    if array.shape[0] < degree + 2:
        raise ThrustCurveError(f'points: {array.shape[0]} points cannot validate a degree '
                               f'{degree} fit (need at least {degree + 2})')
    u, t = array[:, 0], array[:, 1]
    if u.min() < 0.0 or u.max() > 1.0:
        raise ThrustCurveError(f'points: commands must lie in [0, 1], got {u.tolist()}')
    if np.any(np.diff(u) <= 0.0):
        raise ThrustCurveError(f'points: commands must be strictly increasing, got {u.tolist()}')
    if t.min() < 0.0:
        raise ThrustCurveError(f'points: thrusts must be >= 0 N, got {t.tolist()}')
    coefficients = np.polynomial.polynomial.polyfit(u, t, degree)
    rms = float(np.sqrt(np.mean((np.polynomial.polynomial.polyval(u, coefficients) - t) ** 2)))
    if rms > residual_limit:
        raise ThrustCurveError(f'points: a degree {degree} polynomial misses them by {rms:.4f} N '
                               f'RMS (max_residual {residual_limit} N): measure again or change '
                               f'the degree')
    fitted = np.polynomial.polynomial.polyval(np.linspace(0.0, 1.0, _TABLE_SIZE), coefficients)
    floor = int(np.argmin(fitted))
    if np.any(np.diff(fitted[floor:]) <= 0.0) or fitted[0] - fitted[floor] > residual_limit:
        raise ThrustCurveError(f'points: the degree {degree} fit is not strictly increasing on '
                               f'[0, 1] (coefficients {coefficients.round(4).tolist()}): no unique '
                               f'command per thrust; use a lower degree or more points')
    return ThrustCurve(coefficients=coefficients, points=array, rms_residual=rms,
                       measured=bool(measured), source=str(source))


def _is_numeric(points) -> bool:
    try:
        np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        return False
    return True


def load_thrust_curve(source: Union[str, Path, Mapping]) -> ThrustCurve:
    """The validated ThrustCurve of a thrust-curve YAML file (format in the module docstring) or
    of its parsed mapping. ThrustCurveError naming the file and the key otherwise."""
    where = str(source) if isinstance(source, (str, Path)) else 'thrust curve'
    document = load_yaml(source, ThrustCurveError) if isinstance(source, (str, Path)) else source
    if not isinstance(document, Mapping) or not isinstance(document.get('thrust_curve'), Mapping):
        raise ThrustCurveError(f'{where}: no thrust_curve mapping at the top level')
    section = document['thrust_curve']
    for key in ('degree', 'max_residual', 'points', 'measured'):
        if key not in section:
            raise ThrustCurveError(f'{where}: thrust_curve.{key} is missing')
    if not isinstance(section['measured'], bool):
        raise ThrustCurveError(f'{where}: thrust_curve.measured: true or false, got '
                               f'{section["measured"]!r}')
    try:
        return fit_thrust_curve(section['points'], section['degree'], section['max_residual'],
                                measured=section['measured'], source=section.get('source', ''))
    except ThrustCurveError as err:
        raise ThrustCurveError(f'{where}: thrust_curve.{err}') from None
