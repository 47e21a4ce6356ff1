"""The bench side of the project: the DAQ seam, clocks, the safety stage and real backends.

Knows nothing of ``controllers`` or ``srarm_twin``.
"""

from .clock import Clock, ClockError, ClockStats, RateMismatchError, StepClock
from .daq import DAQ, DAQError, VoltageRange
from .safety import SafetyStage, SafetyTrip
from .url import ParsedURL, daq_schemes, open_daq, parse_daq_url, register_daq_scheme

__all__ = [
    "Clock",
    "ClockError",
    "ClockStats",
    "DAQ",
    "DAQError",
    "ParsedURL",
    "RateMismatchError",
    "SafetyStage",
    "SafetyTrip",
    "StepClock",
    "VoltageRange",
    "daq_schemes",
    "open_daq",
    "parse_daq_url",
    "register_daq_scheme",
]
