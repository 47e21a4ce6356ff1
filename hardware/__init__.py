"""The bench side of the project: the DAQ seam, clocks, the safety stage and real backends.

Knows nothing of ``controllers`` or ``srarm_twin``. Backends open by URL (`open_daq`):
``serial://`` (the microcontroller bridge, `serial_daq`), ``comedi://`` (the PCI-1711 through
comedilib, `comedi_daq`), ``nidaqmx://`` (NI-DAQmx, `nidaqmx_daq`); each imported on first use.
"""

from hardware.clock import Clock, ClockError, ClockStats, RateMismatchError, StepClock
from hardware.daq import DAQ, DAQError, VoltageRange
from hardware.estop import EStop
from hardware.paced import DeviceClock, PacedDAQ
from hardware.realtime import DeadlineTrip, OverrunPolicy, RealTimeClock, TimingStats, measure_lateness
from hardware.safety import (HARDWARE_DEFAULTS, SOFT_LIMIT_FRACTION, SOFT_LIMITS_FROM_PARAMS, SafetyLimits, SafetyStage,
                     SafetySupervisor, SafetyTrip, angles_to_sensor_volts, default_soft_limits, soft_limits_volts)
from hardware.tuning import TuningReport, TuningRequest, realtime_tuning
from hardware.url import ParsedURL, daq_schemes, open_daq, parse_daq_url, register_daq_scheme

register_daq_scheme("serial", "hardware.serial_daq:open_serial")
register_daq_scheme("comedi", "hardware.comedi_daq:open_comedi")
register_daq_scheme("nidaqmx", "hardware.nidaqmx_daq:open_nidaqmx")

__all__ = [
    "Clock",
    "ClockError",
    "ClockStats",
    "DAQ",
    "DAQError",
    "DeadlineTrip",
    "DeviceClock",
    "EStop",
    "HARDWARE_DEFAULTS",
    "OverrunPolicy",
    "PacedDAQ",
    "ParsedURL",
    "RateMismatchError",
    "RealTimeClock",
    "SOFT_LIMIT_FRACTION",
    "SOFT_LIMITS_FROM_PARAMS",
    "SafetyLimits",
    "SafetyStage",
    "SafetySupervisor",
    "SafetyTrip",
    "StepClock",
    "TimingStats",
    "TuningReport",
    "TuningRequest",
    "VoltageRange",
    "angles_to_sensor_volts",
    "daq_schemes",
    "default_soft_limits",
    "measure_lateness",
    "open_daq",
    "parse_daq_url",
    "realtime_tuning",
    "register_daq_scheme",
    "soft_limits_volts",
]
