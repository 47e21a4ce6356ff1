"""Config plumbing shared by every control law: validation helpers, mapping and TOML I/O.

    cfg = AFIRConfig.from_toml("taps = 12\\nstep_size = 0.002")
    text = cfg.to_toml()              # every field, defaults included
    assert AFIRConfig.from_toml(text) == cfg

Each law's config is a frozen :class:`ControllerConfig` dataclass that validates itself in
``__post_init__`` with the ``check_*`` helpers below; a ``None`` field is ``"off"`` in TOML.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
import os
import tomllib
from collections.abc import Mapping
from typing import Any, TypeVar

__all__ = ["ConfigError", "ControllerConfig", "OFF"]

OFF = "off"
"""How a ``None`` ("disabled") field is spelled in TOML."""

C = TypeVar("C", bound="ControllerConfig")


class ConfigError(ValueError):
    """A controller configuration is invalid: names the field, the value and what was expected."""


def _fail(owner: object, field: str, expected: str, value: object) -> ConfigError:
    return ConfigError(f"{type(owner).__name__}.{field} must be {expected}, got {value!r}")


def _set(owner: object, field: str, value: object) -> None:
    object.__setattr__(owner, field, value)  # frozen dataclass: normalise in __post_init__


def _is_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def check_float(owner: object, field: str, *, expected: str, ok, allow_off: bool = False) -> None:
    """Normalise ``owner.field`` to a finite python float satisfying ``ok(value)``, else raise.

    With ``allow_off`` the field may also be ``None`` or the string ``"off"`` (stored as ``None``).
    """
    value = getattr(owner, field)
    if allow_off and (value is None or (isinstance(value, str) and value.lower() == OFF)):
        _set(owner, field, None)
        return
    if not _is_real(value) or not math.isfinite(float(value)) or not ok(float(value)):
        raise _fail(owner, field, expected, value)
    _set(owner, field, float(value))


def check_int(owner: object, field: str, *, expected: str, ok) -> None:
    """Normalise ``owner.field`` to a python int satisfying ``ok(value)`` (bools rejected)."""
    value = getattr(owner, field)
    if not isinstance(value, numbers.Integral) or isinstance(value, bool) or not ok(int(value)):
        raise _fail(owner, field, expected, value)
    _set(owner, field, int(value))


def check_choice(owner: object, field: str, choices: tuple[str, ...]) -> None:
    """``owner.field`` must be one of ``choices`` (strings); suggests the nearest on a typo."""
    value = getattr(owner, field)
    if value not in choices:
        near = difflib.get_close_matches(value, choices, n=1) if isinstance(value, str) else []
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        expected = "one of " + ", ".join(map(repr, choices))
        raise ConfigError(f"{type(owner).__name__}.{field} must be {expected}, got {value!r}{hint}")


def check_output_stage(owner: object) -> None:
    """The shared output stage's fields: ``u_max`` (volts > 0), ``slew_rate`` (V/s > 0, or None / "off")."""
    check_float(owner, "u_max", expected="a finite number of volts > 0", ok=lambda v: v > 0)
    check_float(
        owner, "slew_rate", expected='"off"/None or a finite number of V/s > 0',
        ok=lambda v: v > 0, allow_off=True,
    )


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    """Base of every law's frozen config dataclass: mapping and TOML conversion."""

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """The config's field names, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_mapping(cls: type[C], mapping: Mapping[str, Any]) -> C:
        """Build from a mapping of field name to value; missing fields take their defaults.

        Raises:
          ConfigError: an unknown key (with a "did you mean" hint) or an invalid value.
        """
        if not isinstance(mapping, Mapping):
            raise ConfigError(
                f"{cls.__name__} needs a mapping of field names to values, "
                f"got {type(mapping).__name__}"
            )
        names = cls.field_names()
        for key in mapping:
            if key not in names:
                near = difflib.get_close_matches(str(key), names, n=1)
                hint = f"; did you mean {near[0]!r}?" if near else ""
                raise ConfigError(
                    f"{cls.__name__} has no field {key!r}{hint} "
                    f"(fields: {', '.join(names)})"
                )
        return cls(**dict(mapping))

    @classmethod
    def from_toml(cls: type[C], source: str | os.PathLike) -> C:
        """Build from TOML: a path to a ``.toml`` file, or the TOML text itself.

        A string with no ``=`` and no newline is taken as a path; the fields sit at top level.
        """
        if isinstance(source, os.PathLike) or ("\n" not in source and "=" not in source and source.strip()):
            where = os.fspath(source)
            try:
                with open(source, "rb") as f:
                    data = tomllib.load(f)
            except FileNotFoundError:
                raise ConfigError(f"{cls.__name__}: no TOML file at {where!r}") from None
            except tomllib.TOMLDecodeError as err:
                raise ConfigError(f"{cls.__name__}: invalid TOML in {where!r}: {err}") from err
            except UnicodeDecodeError as err:
                raise ConfigError(f"{cls.__name__}: {where!r} is not UTF-8 text (a binary file?): {err}") from None
            except IsADirectoryError:
                raise ConfigError(f"{cls.__name__}: {where!r} is a folder, not a TOML file") from None
        else:
            try:
                data = tomllib.loads(str(source))
            except tomllib.TOMLDecodeError as err:
                raise ConfigError(f"{cls.__name__}: invalid TOML text: {err}") from err
        return cls.from_mapping(data)

    def to_mapping(self) -> dict[str, Any]:
        """Every field as plain python values (tuples become lists, ``None`` stays ``None``)."""

        def plain(value: Any) -> Any:
            return [plain(v) for v in value] if isinstance(value, tuple) else value

        return {name: plain(getattr(self, name)) for name in self.field_names()}

    def to_toml(self) -> str:
        """Every field as TOML text (``None`` written as ``"off"``); ``from_toml`` inverts it."""
        import tomli_w  # soft import: only TOML writing needs it

        return tomli_w.dumps({k: OFF if v is None else v for k, v in self.to_mapping().items()})
