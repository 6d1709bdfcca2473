"""One schema: unknown keys, wrong types and out-of-range values fail loudly, by name."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from shared.config import ConfigError, layer, load_config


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
    assert cfg.plant.contact.stiffness == 5e6
    assert cfg.plant.contact.surface == "cylinder"
    assert cfg.impact.speeds_mps == [0.1, 0.2]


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
    assert cfg.plant.contact.stiffness == 4e6
    assert isinstance(cfg.plant.contact.stiffness, float)
    assert cfg.plant.contact.exponent == 1.5


def test_a_config_is_read_only_and_a_layer_makes_a_new_one():
    a = load_config()
    with pytest.raises(ValidationError, match="frozen"):
        a.plant.arm.p1 = 0.0
    b = layer(a, values={"plant.arm.p1": 2.0, "task.cycles": 3})
    assert (a.plant.arm.p1, a.task.cycles) == (3.162, 1)
    assert (b.plant.arm.p1, b.task.cycles) == (2.0, 3)
    with pytest.raises(ConfigError, match="^sweep point: plant.arm.p1: must be > 0.0"):
        layer(a, values={"plant.arm.p1": 0.0}, where="sweep point: ")


def test_the_defaults_file_says_what_the_model_declares():
    """config/rig.toml is the defaults written out for users to copy: it must validate and
    agree with RigConfig's defaults key by key, type by type."""
    import tomllib

    from shared.config import DEFAULTS_FILE, RigConfig

    on_file = tomllib.loads(DEFAULTS_FILE.read_text())
    declared = RigConfig().model_dump()

    def same(a, b, key=""):
        assert type(a) is type(b), key
        if isinstance(a, dict):
            assert a.keys() == b.keys(), key
            for k in a:
                same(a[k], b[k], f"{key}.{k}")
        elif isinstance(a, list):
            assert len(a) == len(b), key
            for i, (x, y) in enumerate(zip(a, b, strict=True)):
                same(x, y, f"{key}[{i}]")
        else:
            assert a == b, key

    same(on_file, declared)
    assert load_config([DEFAULTS_FILE]) == RigConfig()


def test_every_key_is_declared_with_a_doc():
    from pydantic import BaseModel

    from shared.config import RigConfig

    def walk(model, prefix=""):
        for name, f in model.model_fields.items():
            if isinstance(f.annotation, type) and issubclass(f.annotation, BaseModel):
                walk(f.annotation, f"{prefix}{name}.")
            else:
                assert f.description and "\n" not in f.description, f"{prefix}{name}"

    walk(RigConfig)


def test_a_stored_config_reads_back_leniently():
    from shared.config import config_from_log

    cfg = load_config(overrides=["plant.wall.zeta_m=0.004"])
    same, dropped = config_from_log(cfg.model_dump())
    assert same == cfg and dropped == []
    stored = cfg.model_dump()
    stored["servo"]["renamed_gain"] = 3.0  # a key an older rig had
    stored["run"]["watchdog_s"] = 99.0  # out of today's range
    del stored["task"]["cycles"]  # a key added since
    got, dropped = config_from_log(stored)
    assert sorted(dropped) == ["run.watchdog_s", "servo.renamed_gain"]
    assert got.plant.wall.zeta_m == 0.004 and got.run.watchdog_s == 10.0
    assert got.task.cycles == 1
