"""What users type — names, mapping keys, TOML — checked with errors that help.

  raise ParameterError(f"unknown preset {name!r}{did_you_mean(name, presets)}")
  refuse_unknown(data, known, where=origin, error=RecordingError, label="keys")
  data = read_toml(path, what="threshold", error=ThresholdError)   # missing, binary, > 1 MiB, bad TOML
"""

from __future__ import annotations

import difflib
import math
import os
import tomllib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any


def finite_number(x: Any) -> bool:
    """Whether x is a finite int or float (a bool is not a number here)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def close_match(name: str, choices: Iterable[str], *, cutoff: float = 0.6) -> str | None:
    """The choice closest to `name` (difflib), or None when none is close enough."""
    near = difflib.get_close_matches(name, list(choices), n=1, cutoff=cutoff)
    return near[0] if near else None


def did_you_mean(name: str, choices: Iterable[str], *, cutoff: float = 0.6) -> str:
    """The hint "; did you mean 'x'?" for the closest of `choices`, or "" when none is close."""
    near = close_match(name, choices, cutoff=cutoff)
    return f"; did you mean {near!r}?" if near is not None else ""


def refuse_unknown(keys: Iterable[str], known: Sequence[str], *, where: str, error: type[Exception],
                   what: str = "key", label: str = "known") -> None:
    """Raise `error` at the first of `keys` not in `known`:
    "{where}: unknown {what} 'x'; did you mean 'y'? ({label}: a, b, c)" (known in its order)."""
    for key in keys:
        if key not in known:
            raise error(f"{where}: unknown {what} {key!r}{did_you_mean(key, known)} ({label}: {', '.join(known)})")


def load_toml(text: str, *, origin: str, error: type[Exception]) -> dict[str, Any]:
    """The table of TOML `text`; `error` "{origin} is not valid TOML: ..." when it is not."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{origin} is not valid TOML: {exc}") from None


#: The largest text file (params, scenarios, mappings, thresholds, ...) read, bytes.
MAX_TEXT_BYTES = 1 << 20


def read_text(path: str | os.PathLike, *, what: str, error: type[Exception]) -> str:
    """The UTF-8 text of the file `path`; `error` "{what} file 'path' does not exist", "... is
    not UTF-8 text (a binary file?)" or "... is larger than 1 MiB" (the path as given)."""
    p, name = Path(path), f"{what} file {str(path)!r}"
    if not p.is_file():
        raise error(f"{name} does not exist" + (" (it is a folder)" if p.is_dir() else ""))
    if p.stat().st_size > MAX_TEXT_BYTES:
        raise error(f"{name} is {p.stat().st_size} bytes, larger than the {MAX_TEXT_BYTES} (1 MiB) a "
                    f"{what} file may have")
    try:
        return p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{name} is not UTF-8 text (a binary file?): byte {exc.start} is "
                    f"0x{exc.object[exc.start]:02x}") from None


def read_toml(path: str | os.PathLike, *, what: str, error: type[Exception]) -> dict[str, Any]:
    """The table of the TOML file `path`; `error` as `read_text`, or "... is not valid TOML: ..."."""
    return load_toml(read_text(path, what=what, error=error), origin=f"{what} file {str(path)!r}", error=error)
