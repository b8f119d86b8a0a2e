"""The mission timeline of a run, one definition for the demo (over ROS), the ROS-free closed loop
and the experiments. Times are sim seconds from the start of the run unless named "of flight"
(0 = the take-off command):

    0                   the hand-held calibration window opens
    calibration_s       calibration finished -> A-hat; the platform is put on the ground
    takeoff_s           arm, take off to the hover point (or fly the helix plan)
    land_s              land (the last ``landing_reserve_s`` of the flight)
    end_s               the end of the run

ROS-free.
"""

import math
from dataclasses import dataclass
from typing import Optional

from ufo_control.core.trajectory import HelixPlan

from .metrics import helix_stages_s

SETTLE_SECONDS = 2.0            # on the ground after calibration, so mocap is fresh to arm
LANDING_RESERVE_SECONDS = 10.0  # the paper's last 10 s of a flight are for landing
HOVER_AFTER_HELIX_S = 10.0      # S4: the paper's hover after the helix, s
HOVER_FLIGHT_S = 120.0          # the paper's hover flights: take-off command to the end, s

# The steps of the timeline, in order.
CALIBRATE, TAKEOFF, LAND, END = 'calibrate', 'takeoff', 'land', 'end'


class MissionError(ValueError):
    """A mission setting is out of range; the message names it."""


@dataclass(frozen=True)
class Mission:
    """calibration_s: hand-held calibration window, s (> 0); flight_s: from the take-off call to
    the end of the run, s, landing included (> landing_reserve_s); landing_reserve_s: the land
    call comes this long before the end, s (>= 0); settle_s: on the ground between calibration
    and take-off, s (>= 0); helix: the HelixPlan the controller flies (its configuration's), or
    None for a hover flight."""
    calibration_s: float = 60.0
    flight_s: float = HOVER_FLIGHT_S
    landing_reserve_s: float = LANDING_RESERVE_SECONDS
    settle_s: float = SETTLE_SECONDS
    helix: Optional[HelixPlan] = None

    def __post_init__(self):
        for name in ('calibration_s', 'flight_s', 'landing_reserve_s', 'settle_s'):
            if not math.isfinite(getattr(self, name)):
                raise MissionError(f'{name}: must be finite, got {getattr(self, name)}')
        if not self.calibration_s > 0:
            raise MissionError(f'calibration_s: must be > 0, got {self.calibration_s}')
        if not self.settle_s >= 0:
            raise MissionError(f'settle_s: must be >= 0, got {self.settle_s}')
        if not self.flight_s > self.landing_reserve_s >= 0:
            raise MissionError(f'flight_s: must exceed landing_reserve_s '
                               f'({self.landing_reserve_s} s), got {self.flight_s}')

    @staticmethod
    def default_flight_s(helix: Optional[HelixPlan]) -> float:
        """The paper's flight, s: 120 s of hover, or the helix plan, S4 and the landing."""
        if helix is None:
            return HOVER_FLIGHT_S
        return (helix.start_after_s + helix.duration_s + HOVER_AFTER_HELIX_S
                + LANDING_RESERVE_SECONDS)

    @property
    def takeoff_s(self) -> float:
        return self.calibration_s + self.settle_s

    @property
    def land_s(self) -> float:
        return self.takeoff_s + self.landing_call_s

    @property
    def end_s(self) -> float:
        return self.takeoff_s + self.flight_s

    @property
    def landing_call_s(self) -> float:
        """The land call, s of flight: until then the vehicle hovers or flies its plan."""
        return self.flight_s - self.landing_reserve_s

    def timeline(self) -> tuple:
        """((sim time s, step), ...) in order: CALIBRATE (finish the window), TAKEOFF (arm and
        take off), LAND, END; the times at which the sim pauses for the operator's calls."""
        return ((self.calibration_s, CALIBRATE), (self.takeoff_s, TAKEOFF),
                (self.land_s, LAND), (self.end_s, END))

    def stages_s(self) -> Optional[dict]:
        """The helix flight's stages S1-S4 (name -> (start, end) s of flight), None when
        hovering."""
        if self.helix is None:
            return None
        return helix_stages_s(self.helix.start_after_s, self.helix.duration_s,
                              HOVER_AFTER_HELIX_S)
