"""Input without bounds is refused in one line, exit 2, before it can fill the memory or
the stack: a config file larger than 1 MiB (`--config /dev/zero`), nesting past 16 levels
in a file or a --set value, a --set longer than 64 KiB, a sweep expanding to more than
100,000 points; an error line that would quote a huge input is cut."""

from __future__ import annotations

import pytest

from rig.cli import main
from rig.sweep import MAX_POINTS, load_spec
from shared.config import MAX_ERROR_CHARS, ConfigError


def _refused(capsys, *argv: str) -> str:
    assert main(["run", "--clock", "inline", *argv]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err
    return lines[0]


def test_a_config_file_past_the_size_bound_is_not_read_to_its_end(capsys, tmp_path):
    assert "larger than 1 MiB: not a config file" in _refused(capsys, "--config", "/dev/zero")
    big = tmp_path / "big.toml"
    big.write_text("".join(f"k{i} = {i}\n" for i in range(150_000)))  # 1.5 MB of keys
    line = _refused(capsys, "--config", str(big))
    assert "larger than 1 MiB" in line and len(line) < MAX_ERROR_CHARS + 20


def test_nesting_past_the_depth_bound_in_a_file_or_a_set(capsys, tmp_path):
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 600 + "]" * 600 + "\n")
    assert "nested too deeply" in _refused(capsys, "--config", str(deep))
    assert "nested too deeply" in _refused(capsys, "--set", "task.cycles=" + "[" * 600
                                           + "]" * 600)
    tables = tmp_path / "tables.toml"
    tables.write_text("[" + ".".join(f"t{i}" for i in range(40)) + "]\nx = 1\n")
    assert "nested too deeply" in _refused(capsys, "--config", str(tables))


def test_a_set_past_the_size_bound(capsys):
    assert "longer than 64 KiB" in _refused(capsys, "--set", "run.experiment=" + "x" * 70_000)


def test_an_error_line_is_cut():
    e = ConfigError("--set k: " + "y" * 100_000 + "\nis wrong")
    assert len(str(e)) <= MAX_ERROR_CHARS and "\n" not in str(e)
    assert str(e).startswith("--set k: yyy") and str(e).endswith("yyy is wrong")
    assert "characters cut]" in str(e)


@pytest.mark.parametrize("spec", [
    '[axes]\nseed = { integers = [1, 200000] }\n',
    '[axes]\n"plant.wall.zeta_m" = { linspace = [0.0, 0.01, 200001] }\n',
    '[axes]\nseed = { integers = [1, 1000] }\n"run.seed" = { integers = [1, 1000] }\n',
    '[sweep]\ndesign = "random"\npoints = 1000000\nseed = 1\n[axes]\nmode = [1, 2]\n',
])
def test_a_sweep_is_bounded_in_points(tmp_path, spec):
    path = tmp_path / "s.toml"
    path.write_text(spec)
    with pytest.raises(ConfigError, match=str(MAX_POINTS)):
        load_spec(path)
