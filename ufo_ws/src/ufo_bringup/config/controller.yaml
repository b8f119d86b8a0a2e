# Parameters of the controller node (ufo_control/controller_node.py), ROS 2 params file.
# Every default is the value we fly and lives in its dataclass, with its description, unit and
# range: ufo_control.core.controller.ControllerGains (gains.*: the paper's hover gains with 3x
# its adaptation rates and our disturbance rejection; ControllerGains.hover() is the paper's
# own), core.flight.FlightConfig (rates, mission.*, position_source, failsafe.*),
# core.supervisor.SupervisorConfig (supervisor.*; docs/safety.md gives the reason for each) and
# controller_node.ControllerNodeConfig. `ros2 param describe /controller <name>` shows them.
# This file holds only what a deployment flies differently; the sim and the hardware fly the
# defaults (the demo adds -p sensor_reliability:=reliable for a repeatable lockstep run).
/**/controller:   # any namespace: /ufo by default, or the remapped one
  ros__parameters: {}
