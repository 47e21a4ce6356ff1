"""The validation interlock: a controller touches hardware only after it passed on the twin.

  record = require_validation("runs/val/validation.json",
                              controller_config_toml=controller.config_toml(),
                              params_toml=params.to_toml())       # raises InterlockError otherwise

`srarm-twin validate` writes validation.json with the sha256 of the controller's full config
and of the parameter set (both as TOML); `srarm-twin hw run` calls `require_validation` with
the config and parameters it is about to run and refuses to start unless the file exists,
passed, and both hashes match (its --override-interlock flag is the loud way round).

Hashes are of the TOML's content, not its spelling: the text is parsed and re-serialised
canonically (sorted keys, JSON) before hashing, so comments, key order and whitespace do not
matter but every value does. `require_validation` also completes a partial file first (a
controller config or parameter file that leaves fields at their defaults hashes as the full
config it builds), using the controller named in the record.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from pathlib import Path
from typing import Any

SCHEMA = "srarm-twin/validation/1"


class InterlockError(RuntimeError):
    """The hardware run may not start: no passing validation matches what it would run."""


def config_hash(toml_text: str) -> str:
    """sha256 (hex) of a TOML document's content: parsed, then dumped as sorted-key JSON.

    Raises ValueError when the text is not TOML.
    """
    try:
        data = tomllib.loads(toml_text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"cannot hash: not valid TOML ({exc})") from None
    canonical = json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=False, default=_plain)
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()


def _plain(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return str(value)  # TOML dates and times


def full_controller_toml(controller: str, toml_text: str) -> str:
    """The controller config as its full TOML (every field), from possibly partial TOML text."""
    from controllers import controller_class

    return controller_class(controller).config_class.from_mapping(tomllib.loads(toml_text)).to_toml()


def full_params_toml(toml_text: str) -> str:
    """The parameter set as its full TOML, from possibly partial TOML text."""
    from .params import TwinParams

    return TwinParams.from_toml(toml_text).to_toml()


def _normalised_hash(text: str, complete) -> str:
    try:
        return config_hash(complete(text))
    except (ValueError, TypeError, LookupError, ImportError):
        return config_hash(text)


def require_validation(validation_path: str | Path, *, controller_config_toml: str, params_toml: str) -> dict:
    """The validation record at validation_path, if it passed and matches; InterlockError otherwise.

    controller_config_toml: the config the hardware run will use (ideally Controller.config_toml()).
    params_toml: the parameter set it was validated against (TwinParams.to_toml()).
    """
    path = Path(validation_path)
    if not path.is_file():
        raise InterlockError(
            f"no validation at {str(path)!r}: run `srarm-twin validate --out {path.parent}` with this controller "
            "config and parameter set first (or pass --override-interlock, which is logged)"
        )
    try:
        record = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InterlockError(f"validation file {str(path)!r} is not readable JSON: {exc}") from None
    if not isinstance(record, dict) or "hashes" not in record or "passed" not in record:
        raise InterlockError(f"{str(path)!r} is not a validation record (no 'passed' and 'hashes'); "
                             "it was not written by `srarm-twin validate`")
    if record.get("passed") is not True:
        failed = record.get("failed") or []
        listed = ", ".join(failed[:6]) + (f" and {len(failed) - 6} more" if len(failed) > 6 else "")
        raise InterlockError(f"validation {str(path)!r} did not pass (failed: {listed or 'unknown'}); "
                             "fix the controller and validate again")
    hashes = record["hashes"]
    controller = str(record.get("controller", {}).get("name", "afir"))
    got_c = _normalised_hash(controller_config_toml, lambda t: full_controller_toml(controller, t))
    got_p = _normalised_hash(params_toml, full_params_toml)
    want_c, want_p = hashes.get("controller_config"), hashes.get("params")
    if got_c != want_c:
        raise InterlockError(
            f"controller config does not match the validated one: sha256 {got_c[:12]}… here, {str(want_c)[:12]}… "
            f"in {str(path)!r} (validated {controller!r} config); validate this config first"
        )
    if got_p != want_p:
        name = record.get("params", {}).get("name", "?")
        raise InterlockError(
            f"parameter set does not match the validated one: sha256 {got_p[:12]}… here, {str(want_p)[:12]}… "
            f"in {str(path)!r} (validated on {name!r}); validate against these parameters first"
        )
    return record
