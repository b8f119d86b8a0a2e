"""The flight summary of a run: one definition for the demo (from its flight bag), the ROS-free
closed loop and the experiments, so summary.json and the experiment tables agree on every
figure. ROS-free; the figures themselves are ufo_sim.core.metrics.
"""

from typing import Iterable, Sequence

import numpy as np

from .metrics import (AIRBORNE_AFTER_TAKEOFF_S, CONVERGENCE_FROM_S, CrashVerdict,
                      airborne_until_s, convergence_time_s, crash_verdict, fault_fields,
                      hover_errors_cm, max_error_cm, resting_height_m, stage_errors_cm,
                      tilt_angles)
from .mission import Mission


def crash_of(mission: Mission, truth: np.ndarray, events: Iterable[dict]) -> CrashVerdict:
    """metrics.crash_verdict of a run flown to ``mission`` (summary.json's ``crashed``): truth
    (K, 8) as flight_summary's, ``events`` summary.json's [{t, kind, message}] (t in s of
    flight). A verdict on the run so far stays the verdict of the whole run: later samples
    cannot move its first violation."""
    truth = np.asarray(truth, dtype=float).reshape(-1, 8)
    t = truth[:, 0] - mission.takeoff_s
    positions = truth[:, 1:4]
    return crash_verdict(t, positions, tilt_angles(truth[:, 4:8]),
                         airborne_from_s=AIRBORNE_AFTER_TAKEOFF_S,
                         airborne_until_s=airborne_until_s(events, mission.landing_call_s),
                         resting_height=resting_height_m(t, positions))


def flight_summary(mission: Mission, truth: np.ndarray, setpoints: np.ndarray,
                   thrust: np.ndarray, events: Iterable[tuple],
                   faults: Sequence[dict] = ()) -> dict:
    """summary.json's flight fields of a run flown to ``mission``:

    - ``faults``, ``events``, ``motors_stopped_s``: metrics.fault_fields;
    - ``crashed``, ``crash_reason``, ``crash_time_s`` (s of flight): metrics.crash_verdict, the
      vehicle airborne from AIRBORNE_AFTER_TAKEOFF_S until the landing call or a failsafe
      landing before it, the ground where its reference point rested before the take-off;
    - ``hover_error_cm`` (the paper's windows), ``max_error_cm`` (from AIRBORNE_AFTER_TAKEOFF_S
      to the landing call) and ``convergence_s`` (None when crashed or never converged);
    - ``stage_error_cm``: per stage S1-S4, only for a helix mission.

    ``truth`` (K, 8): sim time s, position (3,) m world ENU of the reference point, quaternion
    [x, y, z, w] world-from-body; ``setpoints`` (L, 4): sim time s, position (3,) m;
    ``thrust`` (J, 1 + N): sim time s and the commanded rotor thrusts, N; ``events``: (sim time
    s, kind, message) of every flight event, in order; ``faults``: the fault file's entries as
    given."""
    truth = np.asarray(truth, dtype=float).reshape(-1, 8)
    setpoints = np.asarray(setpoints, dtype=float).reshape(-1, 4)
    thrust = np.asarray(thrust, dtype=float)
    if thrust.ndim != 2 or thrust.shape[1] < 1:
        raise ValueError(f'thrust: expected shape (J, 1 + N), got {thrust.shape}')
    summary = fault_fields(faults, events, thrust[:, 0], thrust[:, 1:], mission.takeoff_s)
    t = truth[:, 0] - mission.takeoff_s
    positions = truth[:, 1:4]
    sp_t, sp = setpoints[:, 0] - mission.takeoff_s, setpoints[:, 1:4]
    landing_call = mission.landing_call_s
    verdict = crash_of(mission, truth, summary['events'])
    converges = not verdict.crashed and landing_call > AIRBORNE_AFTER_TAKEOFF_S
    summary.update(
        crashed=verdict.crashed, crash_reason=verdict.reason, crash_time_s=verdict.time_s,
        hover_error_cm=hover_errors_cm(t, positions, sp_t, sp, hover_until_s=landing_call),
        max_error_cm=max_error_cm(t, positions, sp_t, sp, start_s=AIRBORNE_AFTER_TAKEOFF_S,
                                  end_s=landing_call),
        convergence_s=(convergence_time_s(t, positions, sp_t, sp,
                                          start_s=CONVERGENCE_FROM_S, end_s=landing_call)
                       if converges else None))
    stages = mission.stages_s()
    if stages is not None:
        summary['stage_error_cm'] = stage_errors_cm(t, positions, sp_t, sp, stages)
    return summary
