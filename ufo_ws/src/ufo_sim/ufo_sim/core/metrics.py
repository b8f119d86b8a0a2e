"""Flight and calibration figures of a run: what summary.json reports.

All times are seconds of flight (0 = the take-off command), positions world ENU in metres.
"""

from dataclasses import dataclass
from typing import Dict, Iterable, Optional, Sequence

import numpy as np

ARENA_HALF_WIDTH_M = 1.8     # the paper's 3.6 x 3.6 x 2.5 m arena, centred on the origin
ARENA_HEIGHT_M = 2.5
MAX_TILT_RAD = np.deg2rad(75.0)
# The reference point within this of its height at the take-off command while it should fly: it
# hit the ground. A margin over the resting height, since platforms rest at different heights.
GROUND_CONTACT_MARGIN_M = 0.02

HOVER_WINDOWS_S = {'t20_50': (20.0, 50.0), 't50_110': (50.0, 110.0)}
AIRBORNE_AFTER_TAKEOFF_S = 8.0  # take-off takes 5 s: from here on, touching the ground is a crash
# Convergence is measured from the take-off command: an earlier floor (8 s) made an
# already converged flight report the floor, not a measurement.
CONVERGENCE_FROM_S = 0.0


@dataclass(frozen=True)
class CrashVerdict:
    crashed: bool
    reason: Optional[str]     # None when it did not crash
    time_s: Optional[float]   # flight time of the first violation


def _check_track(times, positions, tilt):
    if times.ndim != 1 or positions.shape != (times.size, 3) or tilt.shape != times.shape:
        raise ValueError(f'times (K,), positions (K, 3), tilt (K,) expected; got {times.shape}, '
                         f'{positions.shape}, {tilt.shape}')


def tilt_angles(quaternions: np.ndarray) -> np.ndarray:
    """Angle between body z and world z, rad, of quaternions (K, 4) [x, y, z, w]."""
    q = np.asarray(quaternions, dtype=float)
    if q.ndim != 2 or q.shape[1] != 4:
        raise ValueError(f'quaternions: expected shape (K, 4), got {q.shape}')
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    # z component of R e_z: 1 - 2 (x^2 + y^2)
    cos_tilt = 1.0 - 2.0 * (q[:, 0] ** 2 + q[:, 1] ** 2)
    return np.arccos(np.clip(cos_tilt, -1.0, 1.0))


def resting_height_m(times: np.ndarray, positions: np.ndarray) -> float:
    """Height, m, of the reference point before the take-off command (the last sample before
    flight time 0, or the first sample of a track that starts later): where it rests on the
    ground. ``times`` (K,) s of flight, ``positions`` (K, 3) m world ENU."""
    times, positions = np.asarray(times, dtype=float), np.asarray(positions, dtype=float)
    if times.ndim != 1 or times.size == 0 or positions.shape != (times.size, 3):
        raise ValueError(f'times (K,) with K >= 1 and positions (K, 3) expected; got '
                         f'{times.shape}, {positions.shape}')
    return float(positions[max(int(np.searchsorted(times, 0.0, side='left')) - 1, 0), 2])


def crash_verdict(times: np.ndarray, positions: np.ndarray, tilt: np.ndarray,
                  airborne_from_s: float, airborne_until_s: float,
                  resting_height: float) -> CrashVerdict:
    """Did the flight crash? Tilted past 75 deg, left the arena, or touched the ground while it
    should have been airborne (between ``airborne_from_s`` and ``airborne_until_s``): the
    reference point within GROUND_CONTACT_MARGIN_M of ``resting_height``, m, its height on the
    ground (:func:`resting_height_m`).

    ``times`` (K,) s of flight, ``positions`` (K, 3) m of the reference point, ``tilt`` (K,) rad.
    """
    times, positions, tilt = (np.asarray(a, dtype=float) for a in (times, positions, tilt))
    _check_track(times, positions, tilt)
    flying = times >= 0.0
    checks = (
        ('tilted past 75 deg', flying & (tilt > MAX_TILT_RAD)),
        ('left the arena', flying & ((np.abs(positions[:, 0]) > ARENA_HALF_WIDTH_M)
                                     | (np.abs(positions[:, 1]) > ARENA_HALF_WIDTH_M)
                                     | (positions[:, 2] > ARENA_HEIGHT_M))),
        ('hit the ground', (times >= airborne_from_s) & (times <= airborne_until_s)
         & (positions[:, 2] < resting_height + GROUND_CONTACT_MARGIN_M)),
    )
    first = None
    for reason, violated in checks:
        if np.any(violated):
            t = float(times[np.argmax(violated)])
            if first is None or t < first[1]:
                first = (reason, t)
    if first is None:
        return CrashVerdict(False, None, None)
    return CrashVerdict(True, first[0], first[1])


def _tracks(times, positions, setpoint_times, setpoints):
    """The four arrays as floats, shape-checked (truth (K,) and (K, 3), setpoints (L,), (L, 3))."""
    times, positions = np.asarray(times, float), np.asarray(positions, float)
    setpoint_times, setpoints = np.asarray(setpoint_times, float), np.asarray(setpoints, float)
    if setpoints.shape != (setpoint_times.size, 3) or positions.shape != (times.size, 3):
        raise ValueError('positions (K, 3) with times (K,) and setpoints (L, 3) with '
                         'setpoint_times (L,) expected')
    return times, positions, setpoint_times, setpoints


def _errors(times, positions, setpoint_times, setpoints, selected) -> np.ndarray:
    """truth - setpoint (S, 3) m at the selected truth samples, each against the latest earlier
    setpoint."""
    index = np.clip(np.searchsorted(setpoint_times, times[selected], side='right') - 1,
                    0, setpoint_times.size - 1)
    return positions[selected] - setpoints[index]


def hover_errors_cm(times: np.ndarray, positions: np.ndarray, setpoint_times: np.ndarray,
                    setpoints: np.ndarray, hover_until_s: float) -> Dict[str, Optional[dict]]:
    """Mean absolute position error per axis, cm, over the paper's windows (20-50 s, 50-110 s of
    flight), each cut at ``hover_until_s`` (the landing command); None for an empty window.

    ``times`` (K,) and ``positions`` (K, 3): ground truth; ``setpoint_times`` (L,) and
    ``setpoints`` (L, 3): the controller's setpoint, matched to the truth by the latest earlier one.
    """
    times, positions, setpoint_times, setpoints = _tracks(times, positions, setpoint_times,
                                                          setpoints)
    result: Dict[str, Optional[dict]] = {}
    for name, (start, end) in HOVER_WINDOWS_S.items():
        end = min(end, hover_until_s)
        selected = (times >= start) & (times <= end)
        if end <= start or not np.any(selected) or setpoint_times.size == 0:
            result[name] = None
            continue
        error = np.abs(_errors(times, positions, setpoint_times, setpoints, selected)).mean(
            axis=0) * 100.0
        result[name] = {axis: round(float(v), 3) for axis, v in zip('xyz', error)}
    return result


def max_error_cm(times: np.ndarray, positions: np.ndarray, setpoint_times: np.ndarray,
                 setpoints: np.ndarray, start_s: float, end_s: float) -> Optional[float]:
    """Largest distance, cm, between the truth and the setpoint between ``start_s`` and
    ``end_s`` of flight (same array conventions as :func:`hover_errors_cm`); None if empty."""
    times, positions, setpoint_times, setpoints = _tracks(times, positions, setpoint_times,
                                                          setpoints)
    selected = (times >= start_s) & (times <= end_s)
    if not np.any(selected) or setpoint_times.size == 0:
        return None
    distance = np.linalg.norm(_errors(times, positions, setpoint_times, setpoints, selected),
                              axis=1)
    return round(float(distance.max()) * 100.0, 3)


def calibration_errors(positions_estimated: np.ndarray, positions_true: np.ndarray,
                       rotations_estimated: np.ndarray, rotations_true: np.ndarray) -> dict:
    """RMS position error (cm) over all M IMUs and RMS rotation error (deg) over the propelling
    modules: positions (M, 3) m relative to the GC, rotations (M, 3, 3) module -> body."""
    p_est, p_true = np.asarray(positions_estimated, float), np.asarray(positions_true, float)
    r_est, r_true = np.asarray(rotations_estimated, float), np.asarray(rotations_true, float)
    if p_est.shape != p_true.shape or p_est.ndim != 2 or p_est.shape[1] != 3 \
            or r_est.shape != r_true.shape or r_est.shape != (p_est.shape[0], 3, 3):
        raise ValueError(f'positions (M, 3) and rotations (M, 3, 3) of equal M expected; got '
                         f'{p_est.shape}, {p_true.shape}, {r_est.shape}, {r_true.shape}')
    distance = np.linalg.norm(p_est - p_true, axis=1)
    relative = np.einsum('kji,kjl->kil', r_est[1:], r_true[1:])   # R_est^T R_true
    cos_angle = (np.trace(relative, axis1=1, axis2=2) - 1.0) / 2.0
    angle = np.degrees(np.arccos(np.clip(cos_angle, -1.0, 1.0)))
    return {'position_rmse_cm': round(float(np.sqrt(np.mean(distance ** 2)) * 100.0), 3),
            'rotation_rmse_deg': round(float(np.sqrt(np.mean(angle ** 2))), 3)}


def missing_samples(stamps_s: np.ndarray, period_s: float) -> int:
    """How many samples of a stream with a fixed ``period_s`` (s) are absent between its first and
    last stamp (s, any order, repeats counted once): what a recording lost."""
    stamps = np.asarray(stamps_s, dtype=float)
    if stamps.ndim != 1 or not np.all(np.isfinite(stamps)):
        raise ValueError(f'stamps_s: expected finite shape (K,), got {stamps.shape}')
    if not period_s > 0.0:
        raise ValueError(f'period_s: must be > 0, got {period_s}')
    if stamps.size == 0:
        return 0
    ticks = np.unique(np.round(stamps / period_s).astype(np.int64))
    return int(ticks[-1] - ticks[0] + 1 - ticks.size)


def convergence_time_s(times: np.ndarray, positions: np.ndarray, setpoint_times: np.ndarray,
                       setpoints: np.ndarray, start_s: float, end_s: float,
                       threshold_cm: float = 1.5, window_s: float = 2.0) -> Optional[float]:
    """When the flight converged: the end t_c (s of flight) of the last ``window_s`` window
    within [``start_s``, ``end_s``] whose mean absolute error on some axis exceeds
    ``threshold_cm`` (every later window stays within it); ``start_s`` if none does, None if the
    last window still exceeds it. The figures use ``start_s`` = CONVERGENCE_FROM_S, the take-off
    command, so the take-off itself counts. Arrays as :func:`hover_errors_cm` (truth (K,) and
    (K, 3), setpoints (L,) and (L, 3), m)."""
    times, positions, setpoint_times, setpoints = _tracks(times, positions, setpoint_times,
                                                          setpoints)
    if not window_s > 0 or not end_s > start_s:
        raise ValueError(f'window_s must be > 0 and end_s > start_s, got {window_s}, '
                         f'{start_s}, {end_s}')
    selected = (times >= start_s) & (times <= end_s)
    if not np.any(selected) or setpoint_times.size == 0:
        return None
    t = times[selected]
    error_cm = np.abs(_errors(times, positions, setpoint_times, setpoints, selected)) * 100.0
    # windows [t_j - window_s, t_j] for every sample t_j at least one window into the span
    cumulative = np.vstack([np.zeros(3), np.cumsum(error_cm, axis=0)])
    first = np.searchsorted(t, t - window_s, side='left')
    ends = np.nonzero(t >= start_s + window_s)[0]
    if ends.size == 0:
        return None
    counts = (ends + 1 - first[ends])[:, None]
    means = (cumulative[ends + 1] - cumulative[first[ends]]) / counts
    violating = np.nonzero(np.any(means > threshold_cm, axis=1))[0]
    if violating.size == 0:
        return float(start_s)
    last = ends[violating[-1]]
    if last == ends[-1]:
        return None
    return float(t[last])


def helix_stages_s(start_after_s: float, duration_s: float, hover_after_s: float = 10.0) -> dict:
    """The paper's stages of the trajectory flight, s of flight: S1 take-off (0-10), S2 hover
    (10 - helix start), S3 helix, S4 hover (``hover_after_s`` after it)."""
    end = start_after_s + duration_s
    return {'S1': (0.0, 10.0), 'S2': (10.0, start_after_s), 'S3': (start_after_s, end),
            'S4': (end, end + hover_after_s)}


def stage_errors_cm(times: np.ndarray, positions: np.ndarray, setpoint_times: np.ndarray,
                    setpoints: np.ndarray, stages: Dict[str, tuple]) -> Dict[str, Optional[dict]]:
    """Per stage (name -> (start, end) s of flight): the mean error truth - setpoint per axis
    ('mean', signed, as the paper's trajectory figure) and the mean absolute error ('mean_abs'),
    cm; None for an empty stage. Arrays as :func:`hover_errors_cm`."""
    times, positions, setpoint_times, setpoints = _tracks(times, positions, setpoint_times,
                                                          setpoints)
    result: Dict[str, Optional[dict]] = {}
    for name, (start, end) in stages.items():
        selected = (times >= start) & (times <= end)
        if end <= start or not np.any(selected) or setpoint_times.size == 0:
            result[name] = None
            continue
        error = _errors(times, positions, setpoint_times, setpoints, selected) * 100.0
        result[name] = {
            'mean': {axis: round(float(v), 3) for axis, v in zip('xyz', error.mean(axis=0))},
            'mean_abs': {axis: round(float(v), 3)
                         for axis, v in zip('xyz', np.abs(error).mean(axis=0))}}
    return result


def motors_stopped_s(times: np.ndarray, thrusts: np.ndarray) -> Optional[float]:
    """Flight time (s) from which every rotor command stayed zero until the end, or None when
    the last command was not all zero: ``times`` (J,) s of flight (0 = the take-off command),
    ``thrusts`` (J, N) commanded rotor thrusts, N. Only commands from the take-off on count (a
    flight whose motors never ran gives its first time)."""
    times, thrusts = np.asarray(times, dtype=float), np.asarray(thrusts, dtype=float)
    if times.ndim != 1 or thrusts.ndim != 2 or thrusts.shape[0] != times.size:
        raise ValueError(f'times (J,) and thrusts (J, N) expected; got {times.shape}, '
                         f'{thrusts.shape}')
    flying = times >= -1e-9
    times, thrusts = times[flying], thrusts[flying]
    if times.size == 0:
        return None
    running = np.flatnonzero(np.any(thrusts != 0.0, axis=1))
    if running.size == 0:
        return round(float(times[0]), 3)
    if running[-1] == times.size - 1:
        return None
    return round(float(times[running[-1] + 1]), 3)


def airborne_until_s(events: Iterable[dict], landing_call_s: float) -> float:
    """Until when, s of flight, the vehicle should be airborne: the landing call, or the start
    of a failsafe landing the flight stack flew before it (its touchdown is the landing, not a
    crash; a failsafe that stops the motors in the air is not a landing and does not count).
    ``events``: summary.json's [{t, kind, message}]."""
    landings = [event['t'] for event in events
                if event['kind'] == 'failsafe' and 'failsafe landing' in event['message']]
    return min([landing_call_s, *landings])


def fault_fields(faults: Sequence[dict], events: Iterable[tuple], thrust_times: np.ndarray,
                 thrusts: np.ndarray, takeoff_s: float) -> dict:
    """summary.json's fault fields, one definition for the demo, the closed loop and the
    experiments: ``faults`` (the fault file's entries as given), ``events`` ([{t, kind,
    message}], t in s of flight, from ``events``: (sim time s, kind, message) of every event
    the flight stack reported) and ``motors_stopped_s`` (:func:`motors_stopped_s`).
    ``thrust_times`` (J,) sim time s, ``thrusts`` (J, N) N, ``takeoff_s`` sim time s."""
    thrust_times = np.asarray(thrust_times, dtype=float)
    return {
        'faults': [dict(entry) for entry in faults],
        'events': [{'t': round(float(t) - takeoff_s, 3), 'kind': kind, 'message': message}
                   for t, kind, message in events],
        'motors_stopped_s': motors_stopped_s(thrust_times - takeoff_s, thrusts)}
