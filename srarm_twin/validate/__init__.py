"""Validation: a controller proves itself on the twin before it may touch hardware.

  result = validate(ValidationConfig(controller="afir", params="lab-arm", variants=256))
  write_outputs(result, Path("runs/val"))      # validation.json, validation.md, PNG plots
  result.passed, result.failed

The scenario suite on the nominal twin and a Monte-Carlo robustness sweep (one BatchTwin per
chunk through the one loop, on a process pool or a Dask cluster); every check pass/fail with
its worst variant; stability margins from MuJoCo's linearisation. `srarm_twin.validate.interlock`
reads the file before a hardware run.
"""

from srarm_twin.validate.core import SUITE, ValidationConfig, ValidationResult, validate
from srarm_twin.validate.report import write_outputs
from srarm_twin.validate.sweep import dask_executor, local_executor

__all__ = ["SUITE", "ValidationConfig", "ValidationResult", "dask_executor", "local_executor", "validate",
           "write_outputs"]
