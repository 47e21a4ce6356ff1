"""Validation: a controller proves itself on the twin before it may touch hardware.

  result = validate(ValidationConfig(controller="afir", params="lab-arm", variants=256))
  write_outputs(result, Path("runs/val"))      # validation.json, validation.md, PNG plots
  result.passed, result.failed

The scenario suite on the nominal twin and a Monte-Carlo robustness sweep (one BatchTwin per
chunk through the one loop, on a process pool or a Dask cluster); every check pass/fail with
its worst variant; stability margins from MuJoCo's linearisation. `srarm_twin.validate.interlock`
reads the file before a hardware run.
"""

from srarm_twin.validate.checks import CHECKS, Check, Figure, Limits, judge, measure
from srarm_twin.validate.core import SUITE, ValidationConfig, ValidationResult, load_user_scenarios, plan, to_record, validate
from srarm_twin.validate.harness import ArrayRecorder, BatchRun, RecordingSafety, run_variants
from srarm_twin.validate.margins import ControllerPolynomials, DiscretePlant, Margins, controller_polynomials, discrete_plant, \
    loop_margins, margins_of
from srarm_twin.validate.report import write_outputs
from srarm_twin.validate.spreads import LOOP_DELAY, Spread, SpreadError, Variant, default_spreads, load_spreads, sample_variants
from srarm_twin.validate.sweep import RunTask, TaskResult, dask_executor, execute_task, local_executor, run_tasks
from srarm_twin.validate.thresholds import ThresholdError, Thresholds, load_thresholds

__all__ = [
    "ArrayRecorder", "BatchRun", "CHECKS", "Check", "ControllerPolynomials", "DiscretePlant",
    "Figure", "LOOP_DELAY", "Limits", "Margins", "RecordingSafety", "RunTask", "SUITE", "Spread", "SpreadError",
    "TaskResult", "ThresholdError", "Thresholds", "ValidationConfig", "ValidationResult", "Variant",
    "controller_polynomials", "dask_executor", "default_spreads", "discrete_plant",
    "execute_task", "judge", "load_spreads", "load_thresholds", "load_user_scenarios", "local_executor",
    "loop_margins", "margins_of", "measure", "plan", "run_tasks", "run_variants", "sample_variants", "to_record",
    "validate", "write_outputs",
]
