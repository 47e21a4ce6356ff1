"""Registry: names resolve, "module:Class" loads a user's law, mistakes get helpful errors."""

from __future__ import annotations

import dataclasses
from types import MappingProxyType

import pytest

from controllers import (
    AFIRConfig,
    AFIRController,
    Controller,
    ControllerConfig,
    OpenLoopController,
    PIDController,
    controller_class,
    controller_names,
    make_controller,
)
from controllers.base import as_scalar_input
from controllers.config import check_float


@dataclasses.dataclass(frozen=True)
class GainConfig(ControllerConfig):
    gain: float = 2.0

    def __post_init__(self) -> None:
        check_float(self, "gain", expected="a finite number", ok=lambda v: True)


class GainController(Controller):
    """A user's own law: u = gain * e, no output stage."""

    config_class = GainConfig

    def __init__(self, config, dt, *, batch=None):
        super().__init__(config, dt, batch=batch)
        self.reset()

    def reset(self) -> None:
        self._e = 0.0

    def step(self, reference, measurement):
        r = as_scalar_input(reference, "reference")
        self._e = r - as_scalar_input(measurement, "measurement")
        return self.config.gain * self._e

    @property
    def state(self):
        return MappingProxyType({"error": self._e})


class NotAController:
    config_class = GainConfig


class NoConfigClass(Controller):
    reset = step = state = None  # type: ignore[assignment]


def test_names_resolve():
    assert controller_names() == ("afir", "none", "pid")
    assert controller_class("afir") is AFIRController
    assert controller_class("pid") is PIDController
    assert controller_class("none") is OpenLoopController
    assert controller_class("AFIR") is AFIRController


def test_unknown_name_suggests_the_nearest():
    with pytest.raises(ValueError, match=r"unknown controller 'afri'; did you mean 'afir'\?"):
        controller_class("afri")
    with pytest.raises(ValueError, match=r"unknown controller 'zzz' \(known: afir, none, pid"):
        controller_class("zzz")


def test_module_class_loads_a_user_controller():
    cls = controller_class(f"{__name__}:GainController")
    assert cls is GainController
    ctl = make_controller(f"{__name__}:GainController", {"gain": 3.0}, dt=1e-3)
    assert ctl.step(1.0, 0.5) == 1.5
    assert "gain = 3.0" in ctl.config_toml()


@pytest.mark.parametrize(
    ("path", "error", "match"),
    [
        ("no_such_module_xyz:Thing", ImportError, "cannot import module 'no_such_module_xyz'"),
        (f"{__name__}:GainControler", ImportError, r"no class 'GainControler'; did you mean 'Gain"),
        (f"{__name__}:NotAController", TypeError, "is not a controllers.Controller subclass"),
        (f"{__name__}:NoConfigClass", TypeError, "needs a class attribute config_class"),
        (":Thing", ValueError, "must look like"),
    ],
)
def test_module_class_errors_are_clear(path, error, match):
    with pytest.raises(error, match=match):
        controller_class(path)


def test_make_controller_takes_mapping_toml_text_path_or_instance(tmp_path):
    by_map = make_controller("afir", {"taps": 4}, dt=1e-3)
    by_text = make_controller("afir", "taps = 4\n", dt=1e-3)
    path = tmp_path / "afir.toml"
    path.write_text(AFIRConfig(taps=4).to_toml())
    by_path = make_controller("afir", path, dt=1e-3)
    by_str_path = make_controller("afir", str(path), dt=1e-3, batch=8)
    by_instance = make_controller("afir", AFIRConfig(taps=4), dt=1e-3)
    for ctl in (by_map, by_text, by_path, by_str_path, by_instance):
        assert ctl.config == AFIRConfig(taps=4)
    assert by_str_path.batch == 8 and by_map.batch is None and by_map.dt == 1e-3


def test_make_controller_defaults():
    ctl = make_controller("none", dt=1e-3)
    assert ctl.config.slew_rate is None and ctl.config.u_max == 10.0
    assert ctl.step(12.0, 0.0) == 10.0
    assert dict(ctl.state) == {"error": 12.0}
