"""The stale-kernel guard (shared/jitcache.py): a change to any kernel source drops every
cached kernel of the rig's packages once; anything else leaves them. The first run's
count of the kernels numba compiles, which a cached kernel is not part of."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from shared.jitcache import drop_stale, uncompiled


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


_KERNELS = '''from numba import njit


@njit(cache=True, inline="always")
def _twice(x):
    return 2 * x


@njit(cache=True)
def four_times(x):
    return _twice(_twice(x))
'''


def _calls_in_a_fresh_process(root: Path, pkg: str) -> list:
    """What watch_compiles reports while another process calls the kernel (its own
    numba, the cache on disk as this one left it)."""
    code = (f"import sys; sys.path.insert(0, {str(root)!r})\n"
            "from pathlib import Path\n"
            "from shared.jitcache import watch_compiles\n"
            "calls = []\n"
            f"with watch_compiles(lambda d, o: calls.append([d, o]), Path({str(root)!r}), "
            f"({pkg!r},)):\n"
            f"    from {pkg}.kern import four_times\n"
            "    assert four_times(3) == 12\n"
            "print(calls)\n")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120, env=env)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@pytest.mark.slow
def test_a_first_call_is_counted_as_compiled_and_a_cached_one_is_not(tmp_path):
    pkg = f"kpkg_{uuid.uuid4().hex[:8]}"
    (tmp_path / pkg).mkdir()
    (tmp_path / pkg / "__init__.py").write_text("")
    (tmp_path / pkg / "kern.py").write_text(_KERNELS)
    # one kernel of its own: the inlined helper has no machine code to cache
    assert uncompiled(tmp_path, (pkg,)) == 1
    assert _calls_in_a_fresh_process(tmp_path, pkg) == [[1, 1]]  # compiled: 1 of 1
    assert uncompiled(tmp_path, (pkg,)) == 0  # its index file is there now
    assert _calls_in_a_fresh_process(tmp_path, pkg) == []  # loaded from the cache
