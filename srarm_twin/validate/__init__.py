"""Validation: a controller proves itself on the twin before it may touch hardware.

  result = validate(ValidationConfig(controller="afir", params="lab-arm", variants=256))
  write_outputs(result, Path("runs/val"))      # validation.json, validation.md, PNG plots
  result.passed, result.failed
"""

from srarm_twin.validate.core import SUITE, ValidationConfig, validate
from srarm_twin.validate.report import write_outputs
from srarm_twin.validate.sweep import dask_executor, local_executor

__all__ = ["SUITE", "ValidationConfig", "dask_executor", "local_executor", "validate", "write_outputs"]
