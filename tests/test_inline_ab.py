"""scripts/inline_ab.py's copies of a commit: every import and plug-in name of the rig's
packages points at the copy, so nothing of the work tree leaks into a comparison."""

from __future__ import annotations

import re

from scripts import inline_ab


def test_a_commits_copy_imports_only_itself(tmp_path, monkeypatch):  # noqa: ANN001
    monkeypatch.setattr(inline_ab, "CACHE", tmp_path)
    prefix = inline_ab.tree("HEAD")
    root = tmp_path / prefix
    assert inline_ab.tree("HEAD") == prefix  # made once, then reused
    for p in inline_ab.PACKAGES:
        assert (root / f"{prefix}_{p}").is_dir()
        assert not (root / p).exists()
    names = "|".join(inline_ab.PACKAGES)
    bare_import = re.compile(rf"^\s*(from|import) ({names})\b", re.M)
    bare_plugin = re.compile(rf"\"({names})\.[a-z_]+:")
    for path in [*root.rglob("*.py"), *root.rglob("*.toml")]:
        text = path.read_text()
        assert not bare_import.search(text), path
        assert not bare_plugin.search(text), path
    toml = (root / "config" / "rig.toml").read_text()
    assert f'"{prefix}_servo_dsp.' in toml  # the control law's plug-in name
