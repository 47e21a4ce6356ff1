"""The robustness set: spreads, their TOML overrides, and the seeded draw of variants."""

from __future__ import annotations

import pytest

from srarm_twin import load_params
from srarm_twin.validate.spreads import (
    LOOP_DELAY,
    MIN_BACKLASH,
    Spread,
    SpreadError,
    check_variant_layout,
    default_spreads,
    load_spreads,
    sample_variants,
    spreads_from_mapping,
)

LAB = load_params("lab-arm")


def test_every_parameter_the_issue_names_is_spread_by_default():
    names = set(default_spreads())
    for required in ("link.mass", "link.com", "joint.frictionloss", "joint.damping", "motor.resistance",
                     "motor.kt", "motor.ke", "amplifier.gain", "gear.backlash", "sensor.noise",
                     "sensor.offset", "daq.adc_bits", LOOP_DELAY):
        assert required in names
    assert default_spreads()[LOOP_DELAY].values == (0, 1, 2)


def test_the_draw_is_seeded_and_per_variant():
    a = sample_variants(LAB, default_spreads(), 6, seed=3)
    b = sample_variants(LAB, default_spreads(), 6, seed=3)
    c = sample_variants(LAB, default_spreads(), 6, seed=4)
    assert [v.values for v in a] == [v.values for v in b]
    assert [v.values for v in a] != [v.values for v in c]
    # variant i depends on (seed, i) only: a slice of a campaign draws the same twins
    tail = sample_variants(LAB, default_spreads(), 2, seed=3, first=4)
    assert [v.values for v in tail] == [v.values for v in a[4:]]
    assert [v.id for v in tail] == [4, 5]


def test_drawn_values_stay_within_their_spreads():
    spreads = default_spreads()
    variants = sample_variants(LAB, spreads, 200, seed=0)
    for v in variants:
        assert abs(v.params.link.mass / LAB.link.mass - 1) <= spreads["link.mass"].width
        assert abs(v.params.motor.resistance / LAB.motor.resistance - 1) <= spreads["motor.resistance"].width
        assert abs(v.params.sensor.offset - LAB.sensor.offset) <= spreads["sensor.offset"].width
        assert MIN_BACKLASH <= v.params.gear.backlash <= spreads["gear.backlash"].high
        assert v.params.daq.adc_bits in (0, 12)
        assert v.loop_delay in (0, 1, 2) and v.values[LOOP_DELAY] == v.loop_delay
        assert v.params.sensor.seed == v.values["sensor.seed"]
    assert {v.loop_delay for v in variants} == {0, 1, 2}
    check_variant_layout(variants)  # one model layout: backlash on every variant


def test_relative_spread_of_zero_stays_zero():
    thesis = load_params("thesis-square")  # no Coulomb friction
    for v in sample_variants(thesis, default_spreads(), 10, seed=1):
        assert v.params.joint.frictionloss == 0.0


def test_toml_overrides_replace_and_drop(tmp_path):
    f = tmp_path / "spread.toml"
    f.write_text('[spread."link.mass"]\nkind = "relative"\nwidth = 0.3\n'
                 '[spread."gear.backlash"]\nkind = "off"\n'
                 '[spread."loop.delay"]\nkind = "choice"\nvalues = [2]\n')
    spreads = load_spreads(f)
    assert spreads["link.mass"].width == 0.3
    assert "gear.backlash" not in spreads
    variants = sample_variants(LAB, spreads, 20, seed=0)
    assert all(v.loop_delay == 2 and v.params.gear.backlash == 0.0 for v in variants)
    assert max(abs(v.params.link.mass / LAB.link.mass - 1) for v in variants) > 0.1


def test_defaults_false_starts_from_nothing():
    spreads = spreads_from_mapping({"defaults": False, "spread": {"amplifier.gain": {"kind": "range", "low": 1.0,
                                                                                     "high": 1.1}}})
    assert list(spreads) == ["amplifier.gain"]
    for v in sample_variants(LAB, spreads, 5, seed=0):
        assert 1.0 <= v.params.amplifier.gain <= 1.1
        assert set(v.values) == {"amplifier.gain", "sensor.seed", LOOP_DELAY}


@pytest.mark.parametrize(("mapping", "match"), [
    ({"spread": {"link.mas": {"kind": "relative", "width": 0.1}}}, "did you mean 'link.mass'"),
    ({"spread": {"link.mass": {"kind": "relativ", "width": 0.1}}}, "did you mean 'relative'"),
    ({"spread": {"link.mass": {"kind": "relative", "width": 1.5}}}, "must be < 1"),
    ({"spread": {"link.mass": {"kind": "range", "low": 2.0, "high": 1.0}}}, "low <= high"),
    ({"spread": {"link.mass": {"width": 0.1}}}, "needs a kind"),
    ({"spread": {"link.mass": {"kind": "relative", "widht": 0.1}}}, "did you mean 'width'"),
    ({"spread": {"loop.delay": {"kind": "choice", "values": [0.5]}}}, "whole ticks"),
    ({"spreads": {}}, "did you mean 'spread'"),
])
def test_bad_spreads_say_what_is_wrong(mapping, match):
    with pytest.raises(SpreadError, match=match):
        spreads_from_mapping(mapping)


def test_missing_spread_file_is_one_clear_error(tmp_path):
    with pytest.raises(SpreadError, match="does not exist"):
        load_spreads(tmp_path / "nope.toml")


def test_a_variant_that_is_not_a_valid_twin_is_refused():
    spreads = {"amplifier.gain": Spread("amplifier.gain", "range", low=0.0, high=0.0)}
    with pytest.raises(SpreadError, match="variant 0"):
        sample_variants(LAB, spreads, 1)


def test_mixed_layouts_are_refused():
    a, b = sample_variants(LAB, {"gear.backlash": Spread("gear.backlash", "choice", values=(0.0, 0.001))}, 2)
    variants = [a, b] if (a.params.gear.backlash > 0) != (b.params.gear.backlash > 0) else None
    if variants is None:  # the min-backlash rule puts both on backlash: build a mixed pair directly
        variants = [a, type(a)(1, LAB, 0, {})]
    with pytest.raises(SpreadError, match="backlash"):
        check_variant_layout(variants)
