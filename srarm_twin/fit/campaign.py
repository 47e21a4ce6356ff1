"""Calibration campaigns: one TOML file naming many recordings, each driven its own way.

  campaign = load_campaign("rig.campaign.toml")   # every entry checked, its recording loaded
  result = calibrate_campaign(campaign)           # one parameter set fitted to the fitted entries
  comparisons = compare_campaign(campaign, params)

The file format (keys TOP_KEYS and ENTRY_KEYS, paths relative to the file): docs/ARCHITECTURE.md,
"Campaign files". Every error is one line naming the campaign file and the entry (CampaignError).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from srarm_twin.fit.calibrate import CalibrationConfig, CalibrationError, CalibrationResult, RecordingSetup, calibrate, parse_fit
from srarm_twin.fit.compare import CompareConfig, Comparison, compare, rerun_period, resolve_controller
from srarm_twin.core.params import TwinParams, load_params
from srarm_twin.fit.recording import ColumnMapping, Recording, load_recording
from srarm_twin.core.userinput import load_toml, read_text, refuse_unknown


class CampaignError(ValueError):
    """A campaign file that cannot be run as written (one line, naming the entry)."""


TOP_KEYS = ("params", "fit", "options", "recording")
ENTRY_KEYS = ("name", "path", "mapping", "mode", "controller", "config", "span", "weight", "held_out",
              "window", "rate", "initial", "velocity_window", "after", "restart")
_COMPARE_KEYS = ("mode", "controller", "config", "window", "rate", "initial", "velocity_window", "after",
                 "restart")
#: how far a span may reach past the recording's ends (s): half a sample of slack is not "outside"
SPAN_SLACK = 1e-9


@dataclass(frozen=True)
class CampaignEntry:
    """One recording of a campaign: its data (already loaded and cut to span), how it is
    driven and weighed (setup), and whether it is only compared (held_out)."""

    name: str
    path: Path
    recording: Recording
    setup: RecordingSetup
    held_out: bool = False
    span: tuple[float, float] | None = None


@dataclass(frozen=True)
class Campaign:
    """A loaded campaign: its file, start parameters (None where the file names none), fit
    spec (None likewise), CalibrationConfig options, and entries in file order."""

    path: Path
    params: TwinParams | None
    fit: list[str] | None
    options: dict[str, Any]
    entries: list[CampaignEntry] = field(default_factory=list)

    @property
    def fitted(self) -> list[CampaignEntry]:
        return [e for e in self.entries if not e.held_out]

    @property
    def held_out(self) -> list[CampaignEntry]:
        return [e for e in self.entries if e.held_out]


def is_campaign(path: str | Path) -> bool:
    """Whether path is a campaign file: a .toml holding [[recording]] entries."""
    p = Path(path)
    if p.suffix.lower() != ".toml" or not p.is_file():
        return False
    try:
        data = load_toml(read_text(p, what="campaign", error=CampaignError), origin=str(p), error=CampaignError)
    except CampaignError:
        return False
    return isinstance(data.get("recording"), list)


def load_campaign(path: str | Path) -> Campaign:
    """Read and check a campaign file (every entry's file, mapping, mode, controller, span); the
    recordings loaded and cut to their spans. CampaignError (one line) otherwise."""
    path = Path(path)
    data = load_toml(read_text(path, what="campaign", error=CampaignError), origin=str(path), error=CampaignError)
    refuse_unknown(data, TOP_KEYS, where=str(path), error=CampaignError)
    raw = data.get("recording")
    if not isinstance(raw, list) or not raw:
        raise CampaignError(f"{path}: no recordings; add [[recording]] tables (path, mapping, mode, ...)")
    base = path.parent
    given = data.get("params")
    params = None if given is None else load_params(_resolve(base, given) if _looks_like_file(given) else given)
    fit = data.get("fit")
    if fit is not None:
        fit = [fit] if isinstance(fit, str) else fit
        if not (isinstance(fit, list) and all(isinstance(f, str) for f in fit)):
            raise CampaignError(f"{path}: fit must be a string or a list of strings, got {data['fit']!r}")
    options = data.get("options", {})
    if not isinstance(options, Mapping):
        raise CampaignError(f"{path}: [options] must be a table of calibration settings")
    entries: list[CampaignEntry] = []
    for i, item in enumerate(raw):
        label = f"{path}, recording {i + 1}"
        if not isinstance(item, Mapping):
            raise CampaignError(f"{label}: must be a table ([[recording]])")
        if isinstance(item.get("name"), str):
            label = f"{path}, recording {item['name']!r}"
        try:
            entries.append(_entry(item, base, label))
        except CampaignError:
            raise
        except (ValueError, OSError, ImportError, TypeError, LookupError) as exc:
            raise CampaignError(f"{label}: {exc}") from None
    names = [e.name for e in entries]
    for n in names:
        if names.count(n) > 1:
            raise CampaignError(f"{path}: two recordings are named {n!r}; give each entry its own name")
    if all(e.held_out for e in entries):
        raise CampaignError(f"{path}: every recording is held_out; at least one must be fitted")
    return Campaign(path, params, fit, dict(options), entries)


def _looks_like_file(value: Any) -> bool:
    return isinstance(value, str) and (value.endswith(".toml") or "/" in value)


def _resolve(base: Path, value: str) -> Path:
    p = Path(value).expanduser()
    return p if p.is_absolute() else base / p


def _entry(item: Mapping[str, Any], base: Path, label: str) -> CampaignEntry:
    refuse_unknown(item, ENTRY_KEYS, where=label, error=CampaignError)
    if not isinstance(item.get("path"), str):
        raise CampaignError(f"{label}: give its file, path = \"...\"")
    path = _resolve(base, item["path"])
    if not path.is_file():
        raise CampaignError(f"{label}: file {str(path)!r} does not exist")
    mapping = item.get("mapping")
    if isinstance(mapping, Mapping):
        mapping = ColumnMapping.from_mapping(mapping, origin="inline mapping")
    elif isinstance(mapping, str):
        mapping = ColumnMapping.from_toml(_resolve(base, mapping))
    elif mapping is not None:
        raise CampaignError(f"{label}: mapping must be a file name or an inline table, got {mapping!r}")
    rec = load_recording(path, mapping)                                        # its errors: load_campaign's label
    name = item.get("name") or (path.parent.name if path.stem == "data" else path.stem)
    rec = dataclasses.replace(rec, name=str(name))
    span = item.get("span")
    if span is not None:
        span = _span(span, rec, label)
        rec = rec.window(*span)
    held = item.get("held_out", False)
    if not isinstance(held, bool):
        raise CampaignError(f"{label}: held_out must be true or false, got {held!r}")
    cfg = {k: item[k] for k in _COMPARE_KEYS if k in item}
    if "config" in cfg:
        ccfg = cfg.pop("config")
        cfg["controller_config"] = str(_resolve(base, ccfg)) if _looks_like_file(ccfg) else ccfg
    ctl = cfg.get("controller")
    if isinstance(ctl, str) and ".py:" in ctl and not Path(ctl.partition(".py:")[0]).is_absolute():
        cfg["controller"] = str(base / ctl)                                   # a firmware file beside the campaign
    cfg.setdefault("mode", "windows")
    cmp = CompareConfig(**cfg)
    setup = RecordingSetup(cmp, item.get("weight", 1.0))
    if cmp.mode == "rerun":
        _check_rerun(rec, cmp, label)
    return CampaignEntry(str(name), path, rec, setup, held, span)


def _span(span: Any, rec: Recording, label: str) -> tuple[float, float]:
    ok = (isinstance(span, (list, tuple)) and len(span) == 2
          and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in span))
    if not ok:
        raise CampaignError(f"{label}: span must be [t0, t1] in s, got {span!r}")
    t0, t1 = float(span[0]), float(span[1])
    lo, hi = float(rec.time[0]), float(rec.time[-1])
    if not t1 > t0:
        raise CampaignError(f"{label}: span [{t0:g}, {t1:g}] s is empty (t1 must be after t0)")
    if t0 < lo - SPAN_SLACK or t1 > hi + SPAN_SLACK:
        raise CampaignError(f"{label}: span [{t0:g}, {t1:g}] s lies outside the recording, which spans "
                            f"[{lo:g}, {hi:g}] s")
    return t0, t1


def _check_rerun(rec: Recording, cmp: CompareConfig, label: str) -> None:
    """A rerun entry needs a reference and a controller that can be imported and configured."""
    from controllers import make_controller

    if rec.reference is None:
        raise CampaignError(f"{label}: mode rerun needs a reference column, and the recording has none; "
                            "map one or use mode windows/replay")
    name, ccfg = resolve_controller(rec, cmp)
    try:
        make_controller(name, ccfg, dt=rerun_period(rec, cmp), batch=1)
    except (ImportError, ValueError, TypeError, OSError) as exc:
        raise CampaignError(f"{label}: controller {name!r}: {exc}") from None


# --------------------------------------------------------------------------- running it
def start_params(campaign: Campaign, override: TwinParams | None = None) -> TwinParams:
    p = override or campaign.params
    if p is None:
        raise CampaignError(f"{campaign.path}: no start parameters; add params = \"PRESET or FILE.toml\" "
                            "or give --params")
    return p


def calibration_config(campaign: Campaign, **overrides: Any) -> CalibrationConfig:
    """The campaign's [options] as a CalibrationConfig (per-entry settings live in the setups)."""
    allowed = [f for f in CalibrationConfig.__dataclass_fields__ if f not in _COMPARE_KEYS + ("controller_config",)]
    refuse_unknown(campaign.options, allowed, where=f"{campaign.path} [options]", error=CampaignError)
    try:
        return CalibrationConfig(**{**campaign.options, **overrides})
    except (CalibrationError, TypeError) as exc:
        raise CampaignError(f"{campaign.path} [options]: {exc}") from None


def calibrate_campaign(campaign: Campaign, *, params: TwinParams | None = None, fit: Sequence[str] | None = None,
                       progress: Callable[[str], None] | None = None, **overrides: Any) -> CalibrationResult:
    """One parameter set fitted to every entry not held out (each its own setup); the held-out
    entries reported beside them."""
    start = start_params(campaign, params)
    spec = list(fit) if fit else campaign.fit
    if not spec:
        raise CampaignError(f"{campaign.path}: nothing to fit; add fit = \"NAME[=lo:hi],...\" or give --fit")
    config = calibration_config(campaign, **overrides)
    fitted = campaign.fitted
    return calibrate([e.recording for e in fitted], start, parse_fit(spec, start), config,
                     setups=[e.setup for e in fitted], held_out=[(e.recording, e.setup) for e in campaign.held_out],
                     progress=progress)


def compare_campaign(campaign: Campaign, params: TwinParams | None = None) -> list[tuple[CampaignEntry, Comparison]]:
    """Every entry compared with the twin of params (default: the campaign's), each its own way."""
    p = start_params(campaign, params)
    return [(e, compare(e.recording, p, e.setup.compare)) for e in campaign.entries]
