"""Preprocessing of a recording for the least squares: split at gaps, resample each module onto
a uniform grid by its own stamps (shifted by its time offset), low-pass and differentiate.

Gaps: aggregated IMU sets get lost in bursts (DDS on a busy host, a Raspberry Pi reading 9
IMUs), so the recording is split at gaps longer than ``CalibrationOptions.max_gap_s`` and each
contiguous segment is resampled, filtered and differentiated on its own; one cutoff period is
trimmed at each segment end, where the zero-phase filter sees its padding.
Filtering and differentiation: zero-phase Butterworth low-pass (the paper's 4 Hz) on the gyros;
the regressor W of eqn.imualgorithm is built from the unfiltered averaged rates and then passes
the accelerometers' filter, so both sides see one linear filter (estimators.rate_regressor);
w_bar_dot by fourth-order central differences.
Units: s, Hz, rad/s, m/s^2.
"""

from dataclasses import dataclass

import numpy as np
from scipy.signal import butter, sosfiltfilt

from .errors import CalibrationInputError
from .options import CalibrationOptions
from .recording import Recording


@dataclass(frozen=True, eq=False)
class SamplingPlan:
    """How a recording is resampled and filtered.

    rate_hz: the uniform grid's rate; gyro_sos, accel_sos: the zero-phase Butterworth low-passes
    (second-order sections) of the gyros and of both sides of eqn.imualgorithm; edge: samples
    trimmed at either end of each segment; bounds (S, 2): [start, stop) set indices of the
    contiguous segments; kept_bounds: those long enough to filter, with their grids (G_s,) s.
    """
    rate_hz: float
    gyro_sos: np.ndarray
    accel_sos: np.ndarray
    edge: int
    bounds: np.ndarray
    kept_bounds: list
    grids: list

    @property
    def kept_count(self) -> int:
        """Grid samples left for the least squares, over all kept segments."""
        return sum(grid.size - 2 * self.edge for grid in self.grids)


def plan_sampling(stamps: np.ndarray, options: CalibrationOptions) -> SamplingPlan:
    """The grid, filters and segments for ticks ``stamps`` (K,) s; CalibrationInputError when
    every step is a gap or a cutoff is not below the grid's Nyquist frequency."""
    bounds = contiguous_segments(stamps, options.max_gap_s)
    steps = np.diff(stamps)
    contiguous_steps = steps[steps <= options.max_gap_s]
    if options.sample_rate_hz is not None:
        rate_hz = options.sample_rate_hz
    elif contiguous_steps.size:
        # Gaps would bias the median of a recording that is mostly gaps.
        rate_hz = 1.0 / float(np.median(contiguous_steps))
    else:
        raise CalibrationInputError(f'stamps: all {steps.size} steps are gaps longer than '
                                    f'options.max_gap_s = {options.max_gap_s} s; 0.00 s of '
                                    f'contiguous data kept')
    accel_cutoff = (options.gyro_lowpass_hz if options.accel_lowpass_hz is None
                    else options.accel_lowpass_hz)
    for name, cutoff in (('gyro_lowpass_hz', options.gyro_lowpass_hz),
                         ('accel_lowpass_hz', accel_cutoff)):
        if cutoff >= 0.5 * rate_hz:
            raise CalibrationInputError(f'options.{name}: {cutoff} Hz is not below the Nyquist '
                                        f'frequency {0.5 * rate_hz:.3g} Hz of the samples')
    # The paper's 4 Hz low-pass on the gyros; the accelerometers' filter (the same by default)
    # also filters the regressor of eqn.imualgorithm, so both sides see one linear filter.
    gyro_sos = butter(options.filter_order, options.gyro_lowpass_hz, fs=rate_hz, output='sos')
    accel_sos = butter(options.filter_order, accel_cutoff, fs=rate_hz, output='sos')
    # Drop one cutoff period at either end of each segment, where the zero-phase filter sees
    # its padding (less a round-off margin, so a median step of 0.01 s +- 1 ulp trims 25
    # samples at 4 Hz, not 26).
    edge = int(np.ceil(rate_hz / min(options.gyro_lowpass_hz, accel_cutoff) - 1e-6))
    shortest = max(2 * edge + 1, filter_padding(gyro_sos) + 1, filter_padding(accel_sos) + 1)
    kept_bounds = [(first, stop) for first, stop in bounds
                   if uniform_count(stamps[first:stop], rate_hz) >= shortest]
    grids = [stamps[first] + np.arange(uniform_count(stamps[first:stop], rate_hz)) / rate_hz
             for first, stop in kept_bounds]
    return SamplingPlan(rate_hz, gyro_sos, accel_sos, edge, bounds, kept_bounds, grids)


def resample_segments(recording: Recording, plan: SamplingPlan, offsets: np.ndarray) -> list:
    """[(gyro (G, M, 3) rad/s, accel (G, M, 3) m/s^2)] per kept segment on its uniform grid,
    module i's samples taken at its own stamps less offsets[i] (M,) s (its time offset)."""
    both = np.concatenate([recording.gyro, recording.accel], axis=2)
    segments = [resample_modules(recording.module_stamps[first:stop], both[first:stop], grid,
                                 offsets)
                for (first, stop), grid in zip(plan.kept_bounds, plan.grids)]
    return [(segment[:, :, :3], segment[:, :, 3:]) for segment in segments]


def lowpass_trimmed(sos: np.ndarray, segments, edge: int) -> np.ndarray:
    """The zero-phase low-pass ``sos`` of each segment (G_s, ...) along time, ``edge`` samples
    trimmed at either end, concatenated over the segments."""
    return np.concatenate([sosfiltfilt(sos, segment, axis=0)[edge:-edge] for segment in segments])


def central_derivative(samples: np.ndarray, step_s: float) -> np.ndarray:
    """Time derivative of uniformly sampled (K, ...) data, K >= 5: fourth-order central
    differences (f(-2) - 8 f(-1) + 8 f(1) - f(2)) / 12h inside, second order at the two samples
    at either end. Units: those of the samples per second."""
    derivative = np.gradient(samples, step_s, axis=0, edge_order=2)
    derivative[2:-2] = (samples[:-4] - 8.0 * samples[1:-3] + 8.0 * samples[3:-1]
                        - samples[4:]) / (12.0 * step_s)
    return derivative


def contiguous_segments(stamps: np.ndarray, max_gap_s: float) -> np.ndarray:
    """(S, 2) [start, stop) indices of the runs of stamps with no step longer than max_gap_s."""
    breaks = np.flatnonzero(np.diff(stamps) > max_gap_s) + 1
    return np.column_stack([np.concatenate([[0], breaks]),
                            np.concatenate([breaks, [stamps.size]])])


def uniform_count(stamps: np.ndarray, rate_hz: float) -> int:
    """Number of points t0 + n / rate_hz within [stamps[0], stamps[-1]]."""
    return int(np.floor((stamps[-1] - stamps[0]) * rate_hz + 1e-6)) + 1


def resample_modules(module_stamps: np.ndarray, samples: np.ndarray, grid: np.ndarray,
                      offsets: np.ndarray) -> np.ndarray:
    """(G, M, C): module i's samples (K, M, C) taken at module_stamps[:, i] - offsets[i]
    linearly interpolated onto ``grid`` (G,) s (held constant beyond the ends, which the
    filter trims), so every module's row n is the motion at grid[n]."""
    count, num_imus = module_stamps.shape
    times = module_stamps - offsets
    left = np.stack([np.searchsorted(times[:, i], grid, side='right') - 1
                     for i in range(num_imus)], axis=1)
    left = np.clip(left, 0, count - 2)                                        # (G, M)
    columns = np.arange(num_imus)
    t_left, t_right = times[left, columns], times[left + 1, columns]
    weight = np.clip((grid[:, None] - t_left) / (t_right - t_left), 0.0, 1.0)[:, :, None]
    return (1.0 - weight) * samples[left, columns] + weight * samples[left + 1, columns]


def noise_correlation_factor(sos: np.ndarray, length: int) -> float:
    """Variance inflation of a least-squares fit to zero-phase filtered white noise:
    (sum h)^2 / sum h^2 for the filter's impulse response h (about the samples per
    independent sample)."""
    impulse = np.zeros(length)
    impulse[length // 2] = 1.0
    response = sosfiltfilt(sos, impulse)
    return float(response.sum() ** 2 / (response ** 2).sum())


def filter_padding(sos: np.ndarray) -> int:
    """Upper bound of sosfiltfilt's default padding, samples: 3 (2 S + 1) for S second-order
    sections; a segment must be longer than this to be filtered."""
    return 3 * (2 * len(sos) + 1)
