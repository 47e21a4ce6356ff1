"""Validation: a controller proves itself on the twin before it may touch hardware.

  result = validate(ValidationConfig(controller="afir", params="lab-arm", variants=256))
  write_outputs(result, Path("runs/val"))      # validation.json, validation.md, PNG plots
  result.passed, result.failed

The scenario suite on the nominal twin and a Monte-Carlo robustness sweep (one BatchTwin per
chunk through the one loop, on a process pool or a Dask cluster); every check pass/fail with
its worst variant; stability margins from MuJoCo's linearisation. `srarm_twin.interlock`
reads the file before a hardware run.
"""

from .bench import benchmark_sweep, benchmark_validation, physics_floor
from .checks import CHECKS, Check, Figure, Limits, judge, measure
from .core import SUITE, ValidationConfig, ValidationResult, load_user_scenarios, plan, to_record, validate
from .harness import ArrayRecorder, BatchRun, RecordingSafety, run_variants
from .margins import ControllerPolynomials, DiscretePlant, Margins, controller_polynomials, discrete_plant, \
    loop_margins, margins_of
from .report import write_outputs
from .spreads import LOOP_DELAY, Spread, SpreadError, Variant, default_spreads, load_spreads, sample_variants
from .sweep import RunTask, TaskResult, dask_executor, execute_task, local_executor, run_tasks
from .thresholds import ThresholdError, Thresholds, load_thresholds

__all__ = [
    "ArrayRecorder", "BatchRun", "CHECKS", "Check", "ControllerPolynomials", "DiscretePlant",
    "Figure", "LOOP_DELAY", "Limits", "Margins", "RecordingSafety", "RunTask", "SUITE", "Spread", "SpreadError",
    "TaskResult", "ThresholdError", "Thresholds", "ValidationConfig", "ValidationResult", "Variant",
    "benchmark_sweep", "benchmark_validation", "physics_floor", "controller_polynomials", "dask_executor", "default_spreads", "discrete_plant",
    "execute_task", "judge", "load_spreads", "load_thresholds", "load_user_scenarios", "local_executor",
    "loop_margins", "margins_of", "measure", "plan", "run_tasks", "run_variants", "sample_variants", "to_record",
    "validate", "write_outputs",
]
