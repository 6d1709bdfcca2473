"""`rig config schema`: the JSON Schema of a config file agrees with the loader, and
validates every shipped config; `rig config show` prints what a run would use."""

from __future__ import annotations

import json
import tomllib

import jsonschema
import pytest

from shared.config import CONFIG_DIR, ConfigError, json_schema, load_config
from tests.conftest import run_rig


@pytest.fixture(scope="module")
def validator() -> jsonschema.Draft202012Validator:
    schema = json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def _rig_configs() -> list:
    # config/sweeps holds sweep specs (their own format, docs/sweep.md), not rig configs
    return [p for p in sorted(CONFIG_DIR.rglob("*.toml")) if "sweeps" not in p.parts]


def test_every_shipped_config_validates(validator):
    files = _rig_configs()
    assert CONFIG_DIR / "rig.toml" in files and len(files) > 10
    for path in files:
        errors = list(validator.iter_errors(tomllib.loads(path.read_text())))
        assert not errors, f"{path}: {errors[0].message}"


def test_a_resolved_config_validates(validator):
    cfg = load_config([CONFIG_DIR / "modes" / "mode3.toml"], ["task.cycles=2"])
    assert not list(validator.iter_errors(cfg.model_dump()))


@pytest.mark.parametrize("doc", [
    {"plant": {"contact": {"stifness": 1e6}}},        # unknown key
    {"plant": {"contact": {"stiffness": "hard"}}},    # wrong type
    {"plant": {"contact": {"stiffness": -1.0}}},      # out of range
    {"plant": {"wall": {"zeta_m": 0.5}}},             # above the range
    {"servo": {"fv": [20.0]}},                        # wrong length
    {"servo": {"control": "sideways"}},               # not a choice
    {"task": {"cycles": 1.5}},                        # an integer key given a number
    {"servo": {"law": "not a path"}},                 # neither built-in nor import path
])
def test_the_schema_refuses_what_the_loader_refuses(validator, tmp_path, doc):
    assert list(validator.iter_errors(doc))
    path = tmp_path / "bad.toml"
    lines = []

    def emit(prefix: str, node: dict) -> None:
        for k, v in node.items():
            if isinstance(v, dict):
                emit(f"{prefix}{k}.", v)
            else:
                lines.append(f"{prefix}{k} = {json.dumps(v)}")

    emit("", doc)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConfigError):
        load_config([path])


def test_keys_carry_their_defaults_and_docs():
    contact = json_schema()["properties"]["plant"]["properties"]["contact"]["properties"]
    assert contact["stiffness"]["default"] == load_config().plant.contact.stiffness
    assert "penetration" in contact["loss_gap_m"]["description"]


@pytest.mark.slow
def test_cli_schema_and_show():
    out = run_rig("config", "schema")
    assert out.returncode == 0 and json.loads(out.stdout) == json_schema()
    out = run_rig("config", "show", "--mode", "3", "--set", "plant.contact.stiffness=2e6")
    assert out.returncode == 0
    shown = json.loads(out.stdout)  # plain JSON, as the log stores it
    assert shown["mode"]["number"] == 3 and shown["plant"]["contact"]["stiffness"] == 2e6
    bad = run_rig("config", "show", "--set", "plant.contact.stifness=1")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
