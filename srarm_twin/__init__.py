"""srarm-twin: a MuJoCo digital twin of the SR-ARM single-link robot arm."""

from .params import ParameterError, TwinParams, load_params, preset_names

__all__ = ["ParameterError", "TwinParams", "load_params", "preset_names"]
__version__ = "0.1.0"

from . import twin_daq as _twin_daq  # noqa: E402,F401 - registers the twin:// DAQ scheme
