"""`srarm-twin validate`: options, outputs, exit status, and one-line errors."""

from __future__ import annotations

import json

import pytest

from controllers import AFIRConfig
from srarm_twin import load_params
from srarm_twin.cli import main
from srarm_twin.validate.interlock import InterlockError, require_validation

TINY = ["validate", "--preset", "thesis-square", "--suite", "step", "--duration", "4", "--variants", "64",
        "--sweep-duration", "1", "--workers", "1", "--no-plots"]


def test_help_explains_every_option(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["validate", "--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    for option in ("--controller", "--config", "--preset", "--params", "--variants", "--seed", "--spread",
                   "--scenarios", "--dask", "--workers", "--out", "--thresholds", "--sweep-duration"):
        assert option in text


def test_a_tiny_validation_writes_its_outputs_and_feeds_the_interlock(tmp_path, capsys):
    scen = tmp_path / "extra.toml"
    scen.write_text('[[scenario]]\nname = "hold"\nkind = "step"\namplitude = 1.0\nt_step = 0.5\nduration = 3.0\n')
    spread = tmp_path / "spread.toml"
    spread.write_text('[spread."link.mass"]\nkind = "relative"\nwidth = 0.2\n[spread."gear.backlash"]\nkind = "off"\n')
    loose = tmp_path / "th.toml"  # a cold-started AFIR in 4 s is judged on loose thresholds here
    loose.write_text("steady_state = 2.0\nphase_margin = 0.0\nsweep_phase_margin = 0.0\n")
    config = tmp_path / "afir.toml"
    config.write_text("step_size = 0.001\n")
    out = tmp_path / "val"
    code = main([*TINY, "--scenarios", str(scen), "--spread", str(spread), "--thresholds", str(loose),
                 "--config", str(config), "--seed", "5", "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert "PASSED" in printed and "nominal/hold: ok" in printed
    record = json.loads((out / "validation.json").read_text())
    assert record["passed"] and record["seed"] == 5 and record["variants"] == 64
    assert record["spreads"]["link.mass"]["width"] == 0.2 and "gear.backlash" not in record["spreads"]
    assert record["thresholds"]["steady_state"] == 2.0
    assert set(record["scopes"]) == {"nominal/step", "nominal/hold", "sweep/square"}
    assert (out / "validation.md").is_file()
    # the hardware runner's call: the user's partial config file matches the full config validated
    require_validation(out / "validation.json", controller_name="afir", rate_hz=1000.0,
                       controller_config_toml=config.read_text(), params_toml=load_params("thesis-square").to_toml())
    with pytest.raises(InterlockError, match="parameter set does not match"):
        require_validation(out / "validation.json", controller_name="afir", rate_hz=1000.0,
                           controller_config_toml=AFIRConfig().to_toml(), params_toml=load_params("lab-arm").to_toml())


def test_a_failing_validation_exits_1_and_names_the_checks(tmp_path, capsys):
    code = main(["validate", "--preset", "thesis-square", "--suite", "square", "--duration", "12", "--variants", "0",
                 "--controller", "pid", "--workers", "1", "--no-plots", "--out", str(tmp_path / "v"),
                 "--config", str(_pid(tmp_path))])
    printed = capsys.readouterr().out
    assert code == 1
    assert "FAILED" in printed and "FAIL nominal/square/oscillation" in printed
    assert json.loads((tmp_path / "v" / "validation.json").read_text())["passed"] is False


def _pid(tmp_path):
    f = tmp_path / "pid.toml"
    f.write_text("kp = 300.0\n")
    return f


@pytest.mark.parametrize(("extra", "match"), [
    (["--preset", "lab-ram"], "did you mean 'lab-arm'"),
    (["--controller", "afri"], "did you mean 'afir'"),
    (["--suite", "squar"], "did you mean 'square'"),
    (["--config", "/nonexistent/afir.toml"], "no TOML file at"),
    (["--sweep-scenario", "sine2"], "did you mean 'sine'"),
    (["--workers", "0"], "workers must be an integer >= 1, got 0"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, extra, match):
    args = ["validate", "--variants", "1", "--workers", "1", "--out", str(tmp_path / "x"), *extra]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("srarm-twin validate: error:")
    assert pytest.importorskip("re").search(match, err[0]), err[0]


def test_a_bad_spread_file_is_one_line(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text('[spread."link.mas"]\nkind = "relative"\nwidth = 0.1\n')
    assert main(["validate", "--spread", str(f), "--workers", "1", "--out", str(tmp_path / "x")]) == 2
    assert "did you mean 'link.mass'" in capsys.readouterr().err
