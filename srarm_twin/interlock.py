"""The validation interlock: a controller touches hardware only after it passed on the twin.

  record = require_validation("runs/val/validation.json", controller_name="afir", rate_hz=1000.0,
                              controller_config_toml=controller.config_toml(),
                              params_toml=params.to_toml())       # raises InterlockError otherwise

`srarm-twin validate` writes validation.json with the controller's name, the control rate,
and the sha256 of the controller's full config (`config_hash`) and of the parameter set
(`params_hash`); `srarm-twin hw run` calls `require_validation` with the controller name,
rate, config and parameters it is about to run and refuses to start unless the file exists,
is of this schema, passed, names the same controller (the registry name or "module:Class"
as run: another class with the same config fields is another controller) at the same rate,
and both hashes match (its --override-interlock flag is the loud way round).

Hashes are of the TOML's content, not its spelling: the text is parsed and re-serialised
canonically (sorted keys, JSON) before hashing, so comments, key order and whitespace do not
matter but every value does. `require_validation` also completes a partial file first (a
controller config or parameter file that leaves fields at their defaults hashes as the full
config it builds), using the controller named in the record.

The parameter hash identifies the twin the controller was validated on, so it covers every
physical field (noise level, integrator and time step included: they shape what the
validation computed) and leaves out what does not change that twin: the noise generator's
seed (`sensor.seed`, which `--seed` sets) and the documentation fields (`name`,
`description`, `sources`); see `PARAMS_HASH_IGNORES`.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from pathlib import Path
from typing import Any

SCHEMA = "srarm-twin/validation/2"
"""Version 2: params hashed by `params_hash` (seed and documentation left out), rate and
controller name checked. A version 1 record must be validated again."""

#: Dotted keys of a parameter set that `params_hash` leaves out: simulation-only (the sensor
#: noise generator's seed) and documentation. Everything else is the twin and is hashed.
PARAMS_HASH_IGNORES = ("sensor.seed", "name", "description", "sources")


class InterlockError(RuntimeError):
    """The hardware run may not start: no passing validation matches what it would run."""


def config_hash(toml_text: str) -> str:
    """sha256 (hex) of a TOML document's content: parsed, then dumped as sorted-key JSON.

    Raises ValueError when the text is not TOML.
    """
    return _data_hash(_parse(toml_text))


def params_hash(params_toml: str) -> str:
    """sha256 (hex) of a parameter set as the interlock compares it: the full set (a partial
    file is completed with the defaults first), less `PARAMS_HASH_IGNORES`, hashed like
    `config_hash`. Raises ValueError when the text is not TOML."""
    try:
        text = full_params_toml(params_toml)
    except (ValueError, TypeError, LookupError):
        text = params_toml   # not a valid parameter set: hash what it says (it will not match)
    data = _parse(text)
    for dotted in PARAMS_HASH_IGNORES:
        *parents, leaf = dotted.split(".")
        table = data
        for key in parents:
            table = table.get(key) if isinstance(table, dict) else None
        if isinstance(table, dict):
            table.pop(leaf, None)
    return _data_hash(data)


def _parse(toml_text: str) -> dict[str, Any]:
    try:
        return tomllib.loads(toml_text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"cannot hash: not valid TOML ({exc})") from None


def _data_hash(data: dict[str, Any]) -> str:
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


def _controller_key(name: str) -> str:
    """A controller name as the registry resolves it: registered names ignore case and
    surrounding space; a "module:Class" path is taken as written."""
    name = str(name).strip()
    return name if ":" in name else name.lower()


def require_validation(validation_path: str | Path, *, controller_name: str, rate_hz: float,
                       controller_config_toml: str, params_toml: str) -> dict:
    """The validation record at validation_path, if it passed and matches; InterlockError otherwise.

    controller_name: the controller as the hardware run makes it ("afir", "pid", "none" or
    "module:Class", as given to `make_controller`). rate_hz: its control rate, Hz.
    controller_config_toml: the config it will use (ideally Controller.config_toml()).
    params_toml: the parameter set it runs against (TwinParams.to_toml()).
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
    if record.get("schema") != SCHEMA:
        raise InterlockError(f"validation {str(path)!r} is of schema {record.get('schema')!r}, this srarm-twin "
                             f"checks {SCHEMA!r} (its hashes are computed differently); validate again")
    if record.get("passed") is not True:
        failed = record.get("failed") or []
        listed = ", ".join(failed[:6]) + (f" and {len(failed) - 6} more" if len(failed) > 6 else "")
        raise InterlockError(f"validation {str(path)!r} did not pass (failed: {listed or 'unknown'}); "
                             "fix the controller and validate again")
    validated = (record.get("controller") or {}).get("name")
    if validated is None or _controller_key(validated) != _controller_key(controller_name):
        raise InterlockError(
            f"controller {controller_name!r} is not the validated one: {str(path)!r} validated {validated!r}; "
            "another controller class is another controller, even with the same config fields: validate it first"
        )
    want_rate = record.get("rate_hz")
    try:
        same_rate = math.isclose(float(want_rate), float(rate_hz), rel_tol=1e-9)
    except (TypeError, ValueError):
        same_rate = False
    if not same_rate:
        raise InterlockError(
            f"control rate {float(rate_hz):g} Hz is not the validated one: {str(path)!r} validated at "
            f"{want_rate!r} Hz; a controller is validated at the rate it runs (validate with --rate {float(rate_hz):g})"
        )
    hashes = record["hashes"]
    got_c = _normalised_hash(controller_config_toml, lambda t: full_controller_toml(controller_name, t))
    got_p = params_hash(params_toml)
    want_c, want_p = hashes.get("controller_config"), hashes.get("params")
    if got_c != want_c:
        raise InterlockError(
            f"controller config does not match the validated one: sha256 {got_c[:12]}… here, {str(want_c)[:12]}… "
            f"in {str(path)!r} (validated {validated!r} config); validate this config first"
        )
    if got_p != want_p:
        name = record.get("params", {}).get("name", "?")
        raise InterlockError(
            f"parameter set does not match the validated one: sha256 {got_p[:12]}… here, {str(want_p)[:12]}… "
            f"in {str(path)!r} (validated on {name!r}); validate against these parameters first"
        )
    return record
