"""The flight session as parts each flight program reuses (docs/INTERFACES.md):

* :mod:`~offboard.session.telemetry`: the link, its streams, the state assembly and the velocity observer;
* :mod:`~offboard.session.safety`: the safety monitor, a list of checks each with its action;
* :mod:`~offboard.session.core`: the loop, events, stopping, the law's setpoint and the log;
* :mod:`~offboard.session.engagement`: ``offboard serve``'s engagement state machine;
* :mod:`~offboard.session.truth`: PX4 SIH's ground truth beside the estimate;
* :mod:`~offboard.session.config`: exit codes, knobs, results.
"""

from .config import ExitCode, FlightResult, SessionConfig, StatusInfo
from .core import Session
from .truth import euler_deg, truth_tracking_error

__all__ = ["ExitCode", "FlightResult", "Session", "SessionConfig", "StatusInfo", "euler_deg",
           "truth_tracking_error"]
