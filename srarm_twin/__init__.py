"""srarm-twin: a MuJoCo digital twin of the SR-ARM single-link robot arm."""

from srarm_twin.render.gl import prepare_gl_environment as _prepare_gl

_prepare_gl()  # before mujoco is imported: MUJOCO_GL=egl unless the user chose a backend

from srarm_twin.core.params import ParameterError, TwinParams, load_params, preset_names  # noqa: E402

__all__ = ["ParameterError", "TwinParams", "load_params", "preset_names"]
__version__ = "0.1.0"

from srarm_twin.experiments import twin_url as _twin_url  # noqa: E402,F401 - registers the twin:// DAQ scheme
