"""Open a DAQ from a URL-like string, the way pyserial's ``serial_for_url`` picks a transport.

  daq = open_daq("twin://lab-arm")                 # registered by srarm_twin
  daq = open_daq("serial:///dev/ttyACM0?baud=2000000")

The scheme names a backend. Backends register a factory ``f(url: ParsedURL) -> DAQ``;
``hardware`` itself knows nothing of the twin, which registers ``twin`` on import.
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from urllib.parse import parse_qsl, urlsplit

from .daq import DAQ, DAQError


@dataclass(frozen=True)
class ParsedURL:
    """A DAQ URL split into scheme, target and options (all strings)."""

    text: str
    scheme: str
    target: str
    options: dict[str, str] = field(default_factory=dict)

    def option(self, name: str, default: str | None = None) -> str | None:
        return self.options.get(name, default)

    def number(self, name: str, default: float, *, integer: bool = False) -> float:
        """Option `name` as a finite number (an int when integer), `default` when absent;
        DAQError naming the option and what arrived otherwise (ranges: the backend's)."""
        text = self.options.get(name)
        if text is None:
            return default
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            value = None
        if value is None or value != value or value in (float("inf"), float("-inf")):
            raise DAQError(f"{self.text!r}: option {name} must be {'an integer' if integer else 'a finite number'}, "
                           f"got {text!r}")
        return value


DAQFactory = Callable[[ParsedURL], DAQ]

_FACTORIES: dict[str, DAQFactory] = {}
#: Backends imported on first use: scheme -> "module:function".
_LAZY: dict[str, str] = {}


def register_daq_scheme(scheme: str, factory: DAQFactory | str) -> None:
    """Make ``scheme://...`` open with factory (a callable, or "module:function" imported lazily)."""
    if isinstance(factory, str):
        _LAZY[scheme] = factory
    else:
        _FACTORIES[scheme] = factory


def daq_schemes() -> list[str]:
    """Every scheme that can be opened."""
    return sorted(set(_FACTORIES) | set(_LAZY))


def parse_daq_url(text: str) -> ParsedURL:
    """Split ``scheme://target?k=v&...``; a bare name without ``://`` is an error."""
    if "://" not in text:
        raise DAQError(
            f"DAQ URL {text!r} has no scheme; expected one of "
            + ", ".join(f"{s}://..." for s in daq_schemes())
        )
    parts = urlsplit(text)
    target = (parts.netloc + parts.path) if parts.netloc else parts.path
    return ParsedURL(text, parts.scheme, target, dict(parse_qsl(parts.query)))


def open_daq(text: str) -> DAQ:
    """Open the DAQ named by a URL; unknown schemes are refused with the nearest one suggested."""
    url = parse_daq_url(text)
    factory = _FACTORIES.get(url.scheme)
    if factory is None and url.scheme in _LAZY:
        module, _, name = _LAZY[url.scheme].partition(":")
        factory = getattr(importlib.import_module(module), name)
        _FACTORIES[url.scheme] = factory
    if factory is None:
        near = difflib.get_close_matches(url.scheme, daq_schemes(), n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise DAQError(
            f"unknown DAQ scheme {url.scheme!r} in {text!r}{hint} (known: {', '.join(daq_schemes())})"
        )
    daq = factory(url)
    daq.url = text
    return daq
