"""The stale-kernel guard (shared/jitcache.py): a change to any kernel source drops every
cached kernel of the rig's packages once; anything else leaves them."""

from __future__ import annotations

import os
from pathlib import Path

from shared.jitcache import drop_stale


def _tree(root: Path) -> tuple[Path, Path]:
    for pkg in ("a", "b"):
        (root / pkg / "__pycache__").mkdir(parents=True)
    kernel = root / "a" / "kern.py"
    kernel.write_text("from numba import njit\n")
    plain = root / "b" / "cli.py"
    plain.write_text("print('no kernels here')\n")
    return kernel, plain


def _caches(root: Path) -> list[Path]:
    made = [root / "a" / "__pycache__" / "kern.f-3.py311.nbi",
            root / "a" / "__pycache__" / "kern.f-3.py311.1.nbc",
            root / "b" / "__pycache__" / "cli.g-9.py311.nbi"]
    for f in made:
        f.write_bytes(b"cache")
    return made


def _touch(f: Path) -> None:
    st = f.stat()
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))


def test_an_edited_kernel_source_drops_every_cached_kernel_once(tmp_path):
    kernel, plain = _tree(tmp_path)
    pkgs = ("a", "b")
    assert drop_stale(tmp_path, pkgs) == 0  # nothing cached yet: the stamp is written
    made = _caches(tmp_path)
    assert drop_stale(tmp_path, pkgs) == 0 and all(f.exists() for f in made)  # unchanged
    _touch(plain)  # a source without kernels: the caches stay
    assert drop_stale(tmp_path, pkgs) == 0 and all(f.exists() for f in made)
    _touch(kernel)  # a kernel source: every package's caches go, the other one's too
    assert drop_stale(tmp_path, pkgs) == 3 and not any(f.exists() for f in made)
    made = _caches(tmp_path)  # recompiled under the new sources: kept from now on
    assert drop_stale(tmp_path, pkgs) == 0 and all(f.exists() for f in made)
