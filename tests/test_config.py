"""One schema: unknown keys, wrong types and out-of-range values fail loudly, by name."""

from __future__ import annotations

import pytest

from shared.config import ConfigError, load_config


def _write(tmp_path, text: str):
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("text,needle", [
    ("[plant.contact]\nstifness = 1e6\n", "plant.contact.stifness: unknown key"),
    ("[plant.contact]\nstiffness = 'stiff'\n", "plant.contact.stiffness: expected a number"),
    ("[plant.contact]\nstiffness = -1.0\n", "plant.contact.stiffness: must be > 0.0"),
    ("[plant.motor]\ntorque_limit = [245.0]\n", "plant.motor.torque_limit: expected 2 items"),
    ("[plant.tool]\nrunning = 1\n", "plant.tool.running: expected a boolean"),
    ("[plant.contact]\nsurface = 'sphere'\n", "'sphere' is not one of cylinder, none, wall"),
    ("[plant]\narm = 3\n", "plant.arm: expected a table"),
    ("[plant.arm\np1 = 1\n", "TOML syntax error"),
    ("[plant.sensor]\nadc_bits = 12.5\n", "plant.sensor.adc_bits: expected an integer"),
    ("[impact]\nangles_deg = [30.0, 120.0]\n", "impact.angles_deg: must be <= 90.0"),
])
def test_bad_files_name_the_file_and_key(tmp_path, text, needle):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load_config([path])
    assert needle in str(e.value) and str(path) in str(e.value)
    assert "\n" not in str(e.value)


def test_overrides_parse_toml_values_and_bare_words():
    cfg = load_config(overrides=["plant.contact.stiffness=5e6", "plant.contact.surface=cylinder",
                                 "impact.speeds_mps=[0.1, 0.2]"])
    assert cfg["plant"]["contact"]["stiffness"] == 5e6
    assert cfg["plant"]["contact"]["surface"] == "cylinder"
    assert cfg["impact"]["speeds_mps"] == [0.1, 0.2]


@pytest.mark.parametrize("item,needle", [
    ("plant.contact.stiffness", "expected key=value"),
    ("plant.nothing=1", "plant.nothing: unknown key"),
    ("plant.contact.stiffness=-3", "must be > 0.0"),
])
def test_bad_overrides_name_the_key(item, needle):
    with pytest.raises(ConfigError, match=needle):
        load_config(overrides=[item])


def test_ints_are_accepted_for_floats_and_files_layer(tmp_path):
    a = _write(tmp_path, "[plant.contact]\nstiffness = 4000000\n")
    cfg = load_config([a], ["plant.contact.exponent=1.5"])
    assert cfg["plant"]["contact"]["stiffness"] == 4e6
    assert isinstance(cfg["plant"]["contact"]["stiffness"], float)
    assert cfg["plant"]["contact"]["exponent"] == 1.5


def test_defaults_are_fresh_copies():
    a = load_config()
    a["plant"]["arm"]["p1"] = 0.0
    assert load_config()["plant"]["arm"]["p1"] == 3.162
