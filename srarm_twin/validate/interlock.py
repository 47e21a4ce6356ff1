"""The validation interlock: a controller touches hardware only after it passed on the twin.

  record = require_validation("runs/val/validation.json", controller_name="afir", rate_hz=1000.0,
                              controller_config_toml=controller.config_toml(),
                              params_toml=params.to_toml())       # raises InterlockError otherwise
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import math
import tomllib
from pathlib import Path
from typing import Any

from controllers import controller_class

from srarm_twin.core.jsonout import dumps
from srarm_twin.core.params import TwinParams
from srarm_twin.core.userinput import load_toml

SCHEMA = "srarm-twin/validation/3"
"""The record's schema; a record of another must be validated again."""

MIN_VARIANTS = 64
"""The fewest Monte-Carlo variants a validation that unlocks hardware must have passed."""

PACKAGES = ("controllers", "hardware", "srarm_twin")
"""The packages whose source `code_hash` covers (.py, .xml, .toml files)."""

#: Dotted keys that `params_hash` leaves out: the simulated noise's seed and documentation.
PARAMS_HASH_IGNORES = ("sensor.seed", "name", "description", "sources")


class InterlockError(RuntimeError):
    """The hardware run may not start: no passing validation matches what it would run."""


def config_hash(toml_text: str) -> str:
    """sha256 (hex) of a TOML document's content (parsed, dumped as sorted-key JSON); ValueError if not TOML."""
    return _data_hash(load_toml(toml_text, origin="cannot hash: the text", error=ValueError))


def params_hash(params_toml: str) -> str:
    """sha256 (hex) of a parameter set completed with its defaults, less `PARAMS_HASH_IGNORES`,
    hashed like `config_hash`. Raises ValueError when the text is not TOML."""
    try:
        text = TwinParams.from_toml(params_toml).to_toml()
    except (ValueError, TypeError, LookupError):
        text = params_toml   # not a valid parameter set: hash what it says (it will not match)
    data = load_toml(text, origin="cannot hash: the text", error=ValueError)
    for dotted in PARAMS_HASH_IGNORES:   # top-level keys or "section.key"
        section, _, leaf = dotted.rpartition(".")
        table = data.get(section) if section else data
        if isinstance(table, dict):
            table.pop(leaf, None)
    return _data_hash(data)


def _data_hash(data: dict[str, Any]) -> str:
    # json writes a float's nan/inf itself; str() is for what it cannot write (TOML dates and times)
    canonical = json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=False, default=str)
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()


def code_hash(controller_name: str = "afir") -> str:
    """sha256 (hex) of the code a validation ran: every .py, .xml and .toml of PACKAGES (path and
    content), plus a "module:Class" controller's module source."""
    digest = hashlib.sha256()
    package = Path(__file__).resolve().parents[1]   # srarm_twin/, beside controllers/ and hardware/
    # in a source checkout package-dir maps srarm_twin.models to models/
    models = package / "models" if (package / "models").is_dir() else package.parent / "models"
    for root in [*(package.parent / name for name in PACKAGES), models]:
        if not root.is_dir():  # a moved package would otherwise hash as no code at all
            raise RuntimeError(f"code_hash: expected the package folder {root}, found none")
        for f in sorted(root.rglob("*")):
            if f.suffix in (".py", ".xml", ".toml") and "__pycache__" not in f.parts and f.is_file():
                digest.update(str(f.relative_to(root.parent)).encode() + b"\0" + f.read_bytes() + b"\0")
    module, colon, _ = str(controller_name).partition(":")
    if colon and module:
        spec = importlib.util.find_spec(module) if not module.endswith(".py") else None
        origin = Path(module) if spec is None else Path(spec.origin or "")
        if origin.is_file():
            digest.update(b"controller\0" + origin.read_bytes())
    return digest.hexdigest()


def record_digest(record: dict[str, Any]) -> str:
    """sha256 (hex) of a validation record's content, its "digest" field left out."""
    return _data_hash({k: v for k, v in record.items() if k != "digest"})


def full_controller_toml(controller: str, toml_text: str) -> str:
    """The controller config as its full TOML (every field), from possibly partial TOML text."""
    return controller_class(controller).config_class.from_mapping(tomllib.loads(toml_text)).to_toml()


def _controller_key(name: str) -> str:
    """A controller name as the registry resolves it (registered names: case and space ignored)."""
    name = str(name).strip()
    return name if ":" in name else name.lower()


def require_validation(validation_path: str | Path, *, controller_name: str, rate_hz: float,
                       controller_config_toml: str, params_toml: str,
                       scenario: dict[str, Any] | None = None, duration: float | None = None) -> dict:
    """The validation record at validation_path, if it passed and matches; InterlockError otherwise.

    controller_name: as given to `make_controller`. rate_hz: Hz. controller_config_toml,
    params_toml: what the run uses. scenario (`Scenario.to_mapping()`) and duration (s): the
    validation must have run it on the nominal twin at least that long. The record must also be
    intact (digest), from this code (`code_hash`), with ≥ 1 check and MIN_VARIANTS variants."""
    path = Path(validation_path)
    if not path.is_file():
        raise InterlockError(f"no validation at {str(path)!r}: run `srarm-twin validate --out {path.parent}` with "
                             "this controller config and parameter set first (or pass --override-interlock, which is "
                             "logged)")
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
    if record.get("digest") != record_digest(record):
        raise InterlockError(f"validation {str(path)!r} was edited after `srarm-twin validate` wrote it "
                             "(its content does not match its digest); validate again")
    if not record.get("checks"):
        raise InterlockError(f"validation {str(path)!r} ran no checks (an empty suite and no variants): "
                             "it shows nothing; validate with the default suite")
    if record.get("passed") is not True:
        failed = record.get("failed") or []
        listed = ", ".join(failed[:6]) + (f" and {len(failed) - 6} more" if len(failed) > 6 else "")
        raise InterlockError(f"validation {str(path)!r} did not pass (failed: {listed or 'unknown'}); "
                             "fix the controller and validate again")
    _require_coverage(record, path, scenario, duration)
    validated = (record.get("controller") or {}).get("name")
    if validated is None or _controller_key(validated) != _controller_key(controller_name):
        raise InterlockError(f"controller {controller_name!r} is not the validated one: {str(path)!r} validated "
                             f"{validated!r}; another controller class is another controller, even with the same "
                             "config fields: validate it first")
    if record.get("code") != code_hash(controller_name):
        raise InterlockError(f"validation {str(path)!r} was written by other code (code sha256 "
                             f"{str(record.get('code'))[:12]}…, this srarm-twin and controller are "
                             f"{code_hash(controller_name)[:12]}…): the code changed since; validate again")
    want_rate = record.get("rate_hz")
    try:
        same_rate = math.isclose(float(want_rate), float(rate_hz), rel_tol=1e-9)
    except (TypeError, ValueError):
        same_rate = False
    if not same_rate:
        raise InterlockError(f"control rate {float(rate_hz):g} Hz is not the validated one: {str(path)!r} validated "
                             f"at {want_rate!r} Hz; a controller is validated at the rate it runs (validate with "
                             f"--rate {float(rate_hz):g})")
    try:
        got_c = config_hash(full_controller_toml(controller_name, controller_config_toml))
    except (ValueError, TypeError, LookupError, ImportError):
        got_c = config_hash(controller_config_toml)   # not a valid config: hash what it says (it will not match)
    got_p = params_hash(params_toml)
    want_c, want_p = record["hashes"].get("controller_config"), record["hashes"].get("params")
    if got_c != want_c:
        raise InterlockError(f"controller config does not match the validated one: sha256 {got_c[:12]}… here, "
                             f"{str(want_c)[:12]}… in {str(path)!r} (validated {validated!r} config); validate this "
                             "config first")
    if got_p != want_p:
        name = record.get("params", {}).get("name", "?")
        raise InterlockError(f"parameter set does not match the validated one: sha256 {got_p[:12]}… here, "
                             f"{str(want_p)[:12]}… in {str(path)!r} (validated on {name!r}); validate against these "
                             "parameters first")
    return record


def _require_coverage(record: dict[str, Any], path: Path, scenario: dict[str, Any] | None,
                      duration: float | None) -> None:
    """InterlockError unless the record swept enough variants and ran the run's scenario."""
    variants = record.get("variants")
    if not isinstance(variants, int) or variants < MIN_VARIANTS:
        raise InterlockError(f"validation {str(path)!r} swept {variants!r} variants; hardware needs at least "
                             f"{MIN_VARIANTS} (validate with --variants {MIN_VARIANTS} or more)")
    if scenario is None:
        return
    name = scenario.get("name")
    scopes = record.get("scopes") or {}
    same = [s for key, s in scopes.items() if key.startswith("nominal/")
            and _same_signal(s.get("scenario") or {}, scenario)]
    if not same:
        validated = sorted(k.split("/", 1)[1] for k in scopes if k.startswith("nominal/"))
        raise InterlockError(f"validation {str(path)!r} did not run scenario {name!r} on the nominal twin "
                             f"(it ran {', '.join(validated) or 'none'}); validate with --suite including {name}")
    longest = max(float(s.get("duration") or 0.0) for s in same)
    if duration is not None and longest + 1e-9 < duration * (1 - 1e-9):
        raise InterlockError(f"validation {str(path)!r} ran scenario {name!r} for {longest:g} s, this run is "
                             f"{duration:g} s: validate it at least as long (--duration {duration:g})")


def _same_signal(validated: dict[str, Any], run: dict[str, Any]) -> bool:
    """Whether two scenario mappings are the same signal (duration and documentation aside)."""
    run = json.loads(dumps(run, indent=None))   # as it reads back from validation.json (the one writer's rule)
    return validated.get("kind") == run.get("kind") and validated.get("signal") == run.get("signal")
