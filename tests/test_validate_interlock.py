"""The interlock: a hardware run starts only with a passing validation of exactly its config and parameters."""

from __future__ import annotations

import hashlib
import json

import pytest

from controllers import AFIRConfig, PIDConfig, make_controller
from srarm_twin import load_params
from srarm_twin.validate.interlock import (MIN_VARIANTS, SCHEMA, InterlockError, code_hash, config_hash, params_hash,
                                  record_digest, require_validation)
from srarm_twin.core.scenarios import scenario

AFIR = AFIRConfig().to_toml()
LAB = load_params("lab-arm").to_toml()
RUN = {"controller_name": "afir", "rate_hz": 1000.0}   # what the hardware run says it runs


SQUARE = scenario("square").to_mapping()


def seal(record, controller="afir"):
    """What `srarm-twin validate` adds last: the code's sha256 and the record's digest."""
    record["code"] = code_hash(controller)
    record["digest"] = record_digest(record)
    return record


def write_record(path, *, passed=True, controller="afir", config=AFIR, params=LAB, failed=(), rate=1000.0,
                 schema=SCHEMA, variants=MIN_VARIANTS, suite=(SQUARE,), checks=1):
    record = {"schema": schema, "passed": passed, "failed": list(failed),
              "controller": {"name": controller, "config_toml": config},
              "params": {"name": "lab-arm", "toml": params}, "rate_hz": rate, "variants": variants,
              "checks": [{"key": f"nominal/square/check{i}", "passed": passed} for i in range(checks)],
              "scopes": {f"nominal/{sc['name']}": {"scenario": json.loads(json.dumps(sc)), "duration": sc["duration"]}
                         for sc in suite},
              "hashes": {"controller_config": config_hash(config), "params": params_hash(params)}}
    path.write_text(json.dumps(seal(record, controller)))
    return path


def test_config_hash_is_sha256_of_the_content_not_the_spelling():
    a = 'taps = 10\nstep_size = 0.001\n[x]\nname = "y"\n'
    b = '# a comment\nstep_size=0.001\ntaps   = 10\n\n[x]\nname = "y"  # trailing\n'
    assert config_hash(a) == config_hash(b)
    assert config_hash(a) != config_hash(a.replace("0.001", "0.002"))
    canonical = json.dumps({"step_size": 0.001, "taps": 10, "x": {"name": "y"}}, sort_keys=True, separators=(",", ":"))
    assert config_hash(a) == hashlib.sha256(canonical.encode()).hexdigest()
    with pytest.raises(ValueError, match="not valid TOML"):
        config_hash("taps = = 3")


def test_a_matching_passing_validation_is_returned(tmp_path):
    path = write_record(tmp_path / "validation.json")
    record = require_validation(path, **RUN, controller_config_toml=AFIR, params_toml=LAB)
    assert record["passed"] is True


def test_a_partial_config_file_matches_the_full_config_it_builds(tmp_path):
    path = write_record(tmp_path / "validation.json")
    # a user's file that leaves every field but one at its default, and the preset's own file
    require_validation(path, **RUN, controller_config_toml="taps = 10\n", params_toml=LAB)
    assert require_validation(path, **RUN, controller_config_toml=AFIR, params_toml=load_params("lab-arm").to_toml())


def test_missing_file_says_how_to_make_one(tmp_path):
    with pytest.raises(InterlockError, match="no validation at .*srarm-twin validate"):
        require_validation(tmp_path / "validation.json", **RUN, controller_config_toml=AFIR, params_toml=LAB)


def test_a_failed_validation_is_refused_with_its_failures(tmp_path):
    path = write_record(tmp_path / "v.json", passed=False, failed=["sweep/square/steady_state"])
    with pytest.raises(InterlockError, match="did not pass.*sweep/square/steady_state"):
        require_validation(path, **RUN, controller_config_toml=AFIR, params_toml=LAB)


def test_another_controller_config_is_refused(tmp_path):
    path = write_record(tmp_path / "v.json")
    other = AFIRConfig(step_size=0.002).to_toml()
    with pytest.raises(InterlockError, match="controller config does not match"):
        require_validation(path, **RUN, controller_config_toml=other, params_toml=LAB)
    with pytest.raises(InterlockError, match="controller config does not match"):
        require_validation(path, **RUN, controller_config_toml=PIDConfig().to_toml(), params_toml=LAB)


def test_another_parameter_set_is_refused(tmp_path):
    path = write_record(tmp_path / "v.json")
    heavier = load_params("lab-arm").with_values({"link.mass": 0.2}).to_toml()
    with pytest.raises(InterlockError, match="parameter set does not match.*lab-arm"):
        require_validation(path, **RUN, controller_config_toml=AFIR, params_toml=heavier)


@pytest.mark.parametrize("content", ["not json", json.dumps({"hello": 1}), json.dumps([1, 2])])
def test_a_file_that_is_no_validation_is_refused(tmp_path, content):
    path = tmp_path / "v.json"
    path.write_text(content)
    with pytest.raises(InterlockError):
        require_validation(path, **RUN, controller_config_toml=AFIR, params_toml=LAB)


def test_another_control_rate_is_refused(tmp_path):
    path = write_record(tmp_path / "v.json", rate=1000.0)
    with pytest.raises(InterlockError, match=r"control rate 500 Hz is not the validated one.*1000.0 Hz"):
        require_validation(path, controller_name="afir", rate_hz=500.0, controller_config_toml=AFIR, params_toml=LAB)
    assert require_validation(path, controller_name="afir", rate_hz=1000.0 * (1 + 1e-12),
                              controller_config_toml=AFIR, params_toml=LAB)
    norate = tmp_path / "norate.json"
    record = json.loads(path.read_text())
    del record["rate_hz"]
    norate.write_text(json.dumps(seal(record)))
    with pytest.raises(InterlockError, match="control rate"):
        require_validation(norate, **RUN, controller_config_toml=AFIR, params_toml=LAB)


def test_another_controller_class_with_the_same_config_is_refused(tmp_path):
    """hw_fakes:TweakedAFIR reuses AFIRConfig, so its config TOML (and hash) equals afir's:
    only the controller's name tells them apart."""
    tweaked = make_controller("hw_fakes:TweakedAFIR", None, dt=1e-3)
    assert config_hash(tweaked.config_toml()) == config_hash(AFIR)
    path = write_record(tmp_path / "v.json", controller="afir")
    with pytest.raises(InterlockError, match=r"controller 'hw_fakes:TweakedAFIR' is not the validated one.*'afir'"):
        require_validation(path, controller_name="hw_fakes:TweakedAFIR", rate_hz=1000.0,
                           controller_config_toml=tweaked.config_toml(), params_toml=LAB)
    # and the other way round; a registered name is matched as the registry matches it
    path = write_record(tmp_path / "w.json", controller="hw_fakes:TweakedAFIR")
    with pytest.raises(InterlockError, match="not the validated one"):
        require_validation(path, **RUN, controller_config_toml=AFIR, params_toml=LAB)
    assert require_validation(write_record(tmp_path / "x.json"), controller_name=" AFIR", rate_hz=1000.0,
                              controller_config_toml=AFIR, params_toml=LAB)


def test_the_noise_seed_and_the_documentation_are_not_the_twin(tmp_path):
    """`hw run --seed N` sets sensor.seed: the validated twin is the same; its noise level is not."""
    path = write_record(tmp_path / "v.json")
    lab = load_params("lab-arm")
    for same in (lab.with_values({"sensor.seed": 12345}).to_toml(),
                 LAB.replace('name = "lab-arm"', 'name = "my-bench"').replace("Thesis bench", "Our bench")):
        assert require_validation(path, **RUN, controller_config_toml=AFIR, params_toml=same)
    assert params_hash(lab.with_values({"sensor.seed": 7}).to_toml()) == params_hash(LAB) != config_hash(LAB)
    for other in ({"sensor.noise": 0.01}, {"sim.integrator": "RK4"}, {"gear.ratio": 60.0}):
        with pytest.raises(InterlockError, match="parameter set does not match"):
            require_validation(path, **RUN, controller_config_toml=AFIR, params_toml=lab.with_values(other).to_toml())


def test_a_record_of_another_schema_is_refused(tmp_path):
    path = write_record(tmp_path / "v.json", schema="srarm-twin/validation/1")
    with pytest.raises(InterlockError, match=r"schema 'srarm-twin/validation/1'.*validate again"):
        require_validation(path, **RUN, controller_config_toml=AFIR, params_toml=LAB)


def test_interlock_error_is_a_runtime_error():
    assert issubclass(InterlockError, RuntimeError)  # the CLI reports it as one line


def test_an_empty_validation_is_refused(tmp_path):
    """`validate --suite none --variants 0` shows nothing: it must not unlock hardware."""
    path = write_record(tmp_path / "v.json", checks=0, suite=(), variants=0)
    with pytest.raises(InterlockError, match="ran no checks"):
        require_validation(path, **RUN, controller_config_toml=AFIR, params_toml=LAB)


def test_too_few_variants_are_refused(tmp_path):
    path = write_record(tmp_path / "v.json", variants=MIN_VARIANTS - 1)
    with pytest.raises(InterlockError, match=f"swept {MIN_VARIANTS - 1} variants.*at least {MIN_VARIANTS}"):
        require_validation(path, **RUN, controller_config_toml=AFIR, params_toml=LAB)


def test_the_run_scenario_must_have_been_validated_at_least_as_long(tmp_path):
    path = write_record(tmp_path / "v.json")
    run = dict(RUN, controller_config_toml=AFIR, params_toml=LAB)
    assert require_validation(path, **run, scenario=SQUARE, duration=SQUARE["duration"])
    with pytest.raises(InterlockError, match=r"did not run scenario 'sine'.*it ran square"):
        require_validation(path, **run, scenario=scenario("sine").to_mapping(), duration=10.0)
    with pytest.raises(InterlockError, match=r"ran scenario 'square' for 100 s, this run is 200 s"):
        require_validation(path, **run, scenario=SQUARE, duration=200.0)
    shorter = write_record(tmp_path / "w.json", suite=(dict(SQUARE, duration=5.0),))
    with pytest.raises(InterlockError, match=r"for 5 s, this run is 100 s"):
        require_validation(shorter, **run, scenario=SQUARE, duration=100.0)


def test_a_hand_edited_record_is_refused(tmp_path):
    path = write_record(tmp_path / "v.json", passed=False, failed=["nominal/square/check0"])
    record = json.loads(path.read_text())
    record["passed"], record["failed"] = True, []
    path.write_text(json.dumps(record, indent=1))
    with pytest.raises(InterlockError, match="edited after `srarm-twin validate` wrote it"):
        require_validation(path, **RUN, controller_config_toml=AFIR, params_toml=LAB)


def test_a_record_written_by_other_code_is_refused(tmp_path):
    path = write_record(tmp_path / "v.json")
    record = json.loads(path.read_text())
    record["code"] = "0" * 64
    record["digest"] = record_digest(record)   # intact, but of other code
    path.write_text(json.dumps(record))
    with pytest.raises(InterlockError, match="written by other code"):
        require_validation(path, **RUN, controller_config_toml=AFIR, params_toml=LAB)


def test_the_code_hash_covers_every_package(monkeypatch):
    """Each of PACKAGES (and the models) is hashed: leaving one out changes the hash, which a hash of no
    files (a wrong root after a layout change) would not."""
    from srarm_twin.validate import interlock

    full, packages = code_hash("afir"), interlock.PACKAGES
    for name in packages:
        monkeypatch.setattr(interlock, "PACKAGES", tuple(p for p in packages if p != name))
        assert code_hash("afir") != full, name
