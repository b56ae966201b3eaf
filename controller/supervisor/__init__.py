"""Adaptive supervisor of the controller (MATH.md §3–§7, §9.5): :class:`Supervisor` and the parts
it orchestrates, one module each (modes, channels, error detector, rest, history, settings).
"""

from controller.supervisor.error_detector import ErrorDetector, ErrorFilter
from controller.supervisor.history import InputHistory
from controller.supervisor.modes import OmegaState, TauState, Trust
from controller.supervisor.omega import OmegaChannel
from controller.supervisor.rest import ManeuverDetector, RestTracker
from controller.supervisor.settings import RestartPolicy, Retunable, SupervisorSettings
from controller.supervisor.supervisor import MAX_EVENTS, Supervisor
from controller.supervisor.tau import TauChannel, build_delay_estimator

__all__ = [
    "MAX_EVENTS", "ErrorDetector", "ErrorFilter", "InputHistory", "ManeuverDetector",
    "OmegaChannel", "OmegaState", "RestTracker", "RestartPolicy", "Retunable", "Supervisor",
    "SupervisorSettings", "TauChannel", "TauState", "Trust", "build_delay_estimator",
]
