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


_USER_LAW = '''
import dataclasses
from types import MappingProxyType
from controllers import Controller, ControllerConfig


@dataclasses.dataclass(frozen=True)
class HalfConfig(ControllerConfig):
    pass


class Half(Controller):
    config_class = HalfConfig

    def reset(self):
        pass

    def step(self, reference, measurement):
        return 0.5 * (reference - measurement)

    @property
    def state(self):
        return MappingProxyType({})
'''


def test_a_file_path_loads_a_user_controller(tmp_path, monkeypatch):
    law = tmp_path / "rig" / "half_law_file.py"
    law.parent.mkdir()
    law.write_text(_USER_LAW)
    cls = controller_class(f"{law}:Half")
    assert make_controller(f"{law}:Half", dt=0.01).step(2.0, 1.0) == 0.5
    monkeypatch.chdir(tmp_path)
    assert controller_class("rig/half_law_file.py:Half") is cls   # relative to the working directory, once


def test_the_working_directory_is_importable(tmp_path, monkeypatch):
    (tmp_path / "half_law_cwd.py").write_text(_USER_LAW)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("sys.path", [p for p in __import__("sys").path if p not in ("", str(tmp_path))])
    assert make_controller("half_law_cwd:Half", dt=0.01).step(3.0, 1.0) == 1.0


@pytest.mark.parametrize(("path", "match"), [
    ("no_such_law_xyz:Half", r"give the file instead \(path/to/no_such_law_xyz\.py:Half\) or put its folder on PYTHONPATH"),
    ("missing/law.py:Half", r"controller file 'missing/law.py' .* does not exist \(relative paths start at"),
    ("broken_law.py:Half", r"controller file 'broken_law.py' failed to import: SyntaxError"),
])
def test_import_errors_say_how_to_fix_them(tmp_path, monkeypatch, path, match):
    (tmp_path / "broken_law.py").write_text("def (:\n")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ImportError, match=match):
        controller_class(path)
