"""Known model errors to fly with, for comparisons (issue 9: ``--a-hat-error`` and
``--payload-guess-error`` of the demo, the closed loop and the experiments).

- A-hat error F: every entry of the calibrated A-hat multiplied by 1 + F or 1 - F, the signs
  drawn from their own Generator (:func:`a_hat_error_rng`, from the run's seed), so that the
  perturbation does not shift the sim's or the calibration's draws. Applied to what the
  calibration publishes (the flight starts from it; the adaptation then has to find A).
- payload-guess error F: the user's payload-mass guess (``ModuleSpec.payload_mass_guess`` or the
  per-module rule m_n of eqn.mass_estimation) scaled by 1 + F before the calibration, so the mass
  and the inertia in A-hat are built on a wrong payload (F = -0.4: 40 % low).

F = 0 returns the input itself: a run without the flags is unchanged bit for bit.
"""

import math
from dataclasses import dataclass, replace

import numpy as np
from ufo_common.core.modules import ModuleSpec

from ufo_estimation.core.calibration import CalibrationResult

A_HAT_ERROR_MAX = 0.9            # F in [0, 0.9]: 1 - F keeps every entry's sign
PAYLOAD_GUESS_ERROR_LOW = -1.0   # F in (-1, 10): a positive guess, at most 11 x the given one
PAYLOAD_GUESS_ERROR_HIGH = 10.0
# Mixed into the seed: the A-hat error's signs are a stream of their own.
A_HAT_ERROR_STREAM = 9


class ModelErrorError(ValueError):
    """A model-error fraction out of range; the message names it."""


def _number(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value):
        raise ModelErrorError(f'{name}: expected a finite number, got {value!r}')
    return float(value)


def check_a_hat_error(fraction, name: str = 'a_hat_error') -> float:
    """``fraction`` as a float in [0, A_HAT_ERROR_MAX]; ModelErrorError naming ``name``."""
    fraction = _number(fraction, name)
    if not 0.0 <= fraction <= A_HAT_ERROR_MAX:
        raise ModelErrorError(f'{name}: must be in [0, {A_HAT_ERROR_MAX:g}], got {fraction:g}')
    return fraction


def check_payload_guess_error(fraction, name: str = 'payload_guess_error') -> float:
    """``fraction`` as a float in (PAYLOAD_GUESS_ERROR_LOW, PAYLOAD_GUESS_ERROR_HIGH);
    ModelErrorError naming ``name``."""
    fraction = _number(fraction, name)
    if not PAYLOAD_GUESS_ERROR_LOW < fraction < PAYLOAD_GUESS_ERROR_HIGH:
        raise ModelErrorError(f'{name}: must be in ({PAYLOAD_GUESS_ERROR_LOW:g}, '
                              f'{PAYLOAD_GUESS_ERROR_HIGH:g}), got {fraction:g}')
    return fraction


@dataclass(frozen=True)
class ModelError:
    """The model errors of one run: a_hat (F of the A-hat error, 0 = none), payload_guess (F
    of the payload-guess error, 0 = none), seed: the run's seed (the A-hat error's signs)."""
    a_hat: float = 0.0
    payload_guess: float = 0.0
    seed: int = 0

    def __post_init__(self):
        object.__setattr__(self, 'a_hat', check_a_hat_error(self.a_hat))
        object.__setattr__(self, 'payload_guess', check_payload_guess_error(self.payload_guess))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ModelErrorError(f'seed: expected an integer >= 0, got {self.seed!r}')

    @property
    def is_none(self) -> bool:
        """Whether this is no error at all (both fractions 0)."""
        return self.a_hat == 0.0 and self.payload_guess == 0.0

    def modules(self, modules: ModuleSpec) -> ModuleSpec:
        """``modules`` with the payload guess of this error (with_payload_guess_error)."""
        return with_payload_guess_error(modules, self.payload_guess)

    def calibration(self, result: CalibrationResult) -> CalibrationResult:
        """``result`` with the A-hat of this error (with_a_hat_error)."""
        return with_a_hat_error(result, self.a_hat, self.seed)


def a_hat_error_rng(seed: int) -> np.random.Generator:
    """The A-hat error's Generator for a run's ``seed``: independent of the run's own
    Generator (default_rng(seed)), which draws exactly as without the error."""
    return np.random.default_rng([seed, A_HAT_ERROR_STREAM])


def perturb_a_hat(a_hat, fraction: float, rng: np.random.Generator) -> np.ndarray:
    """A new (4, N) array: each entry of ``a_hat`` (4, N) times 1 + s F, s = +-1 drawn from
    ``rng`` per entry (row-major), F = ``fraction`` in [0, A_HAT_ERROR_MAX]. Units as a_hat's.
    fraction 0 returns a copy and draws nothing."""
    fraction = check_a_hat_error(fraction, 'fraction')
    a_hat = np.array(a_hat, dtype=float)
    if a_hat.ndim != 2 or a_hat.shape[0] != 4:
        raise ModelErrorError(f'a_hat: expected shape (4, N), got {a_hat.shape}')
    if fraction == 0.0:
        return a_hat
    signs = 2.0 * rng.integers(0, 2, size=a_hat.shape) - 1.0
    return a_hat * (1.0 + fraction * signs)


def with_a_hat_error(result: CalibrationResult, fraction: float,
                     seed: int) -> CalibrationResult:
    """``result`` with its config_matrix perturbed (perturb_a_hat with a_hat_error_rng(seed));
    the rest (geometry, mass, inertia) as calibrated. fraction 0: ``result`` itself."""
    if check_a_hat_error(fraction) == 0.0:
        return result
    return replace(result, config_matrix=perturb_a_hat(result.config_matrix, fraction,
                                                       a_hat_error_rng(seed)))


def with_payload_guess_error(modules: ModuleSpec, fraction: float) -> ModuleSpec:
    """``modules`` with its payload-mass guess (kg: ``payload_mass_guess``, or the per-module
    rule's m_n) times 1 + ``fraction``. fraction 0: ``modules`` itself."""
    scale = 1.0 + check_payload_guess_error(fraction)
    if scale == 1.0:
        return modules
    if modules.payload_mass_guess is not None:
        return replace(modules, payload_mass_guess=modules.payload_mass_guess * scale)
    return replace(modules, payload_mass_per_module=modules.payload_mass_per_module * scale)
