"""numba's cache folder is keyed on the kernel sources (flowtrack.planner.jit_cache): an edit of
any kernel file, a callee in another module included, gives another folder, so no cached kernel
is ever stale."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numba.core.config as numba_config

from flowtrack.planner import jit_cache

ROOT = jit_cache.PACKAGE_ROOT


def _copy_sources(dest: Path) -> None:
    for f in jit_cache.kernel_sources():
        target = dest / f.relative_to(ROOT)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(f, target)


def test_key_follows_every_kernel_source_not_the_location(tmp_path):
    _copy_sources(tmp_path)
    assert jit_cache.source_key(tmp_path) == jit_cache.source_key()  # the same sources elsewhere
    # A callee in another module than its cached callers (the rollout inlines the IFDS).
    callee = tmp_path / "planner" / "avoidance" / "ifds.py"
    callee.write_text(callee.read_text() + "\n# edited\n")
    edited = jit_cache.source_key(tmp_path)
    assert edited != jit_cache.source_key()
    # And one outside planner/.
    _copy_sources(tmp_path)
    vehicle = tmp_path / "sim" / "vehicles" / "pointmass.py"
    vehicle.write_text(vehicle.read_text().replace("\n", "\n\n", 1))
    assert jit_cache.source_key(tmp_path) not in (edited, jit_cache.source_key())


def test_cache_dir_under_the_root_the_variable_names(tmp_path, monkeypatch):
    monkeypatch.setenv(jit_cache.CACHE_ENV, str(tmp_path))
    assert jit_cache.cache_dir() == tmp_path / jit_cache.source_key()


def test_every_module_with_jitted_code_is_hashed():
    hashed = set(jit_cache.kernel_sources())
    jitted = [
        f
        for d in ("planner", "sim", "gym")
        for f in (ROOT / d).rglob("*.py")
        if re.search(r"^\s*@(numba\.)?(njit|jit|vectorize|guvectorize)\b", f.read_text(), re.M)
    ]
    assert jitted, "no jitted module found: the scan is wrong"
    missing = [str(f.relative_to(ROOT)) for f in jitted if f not in hashed]
    assert not missing, f"jitted modules outside jit_cache.kernel_sources: {missing}"


def test_this_process_kernels_cache_in_the_keyed_folder():
    from flowtrack.sim.world.clearance import _refine  # private on purpose: any cached kernel of this process

    folder = jit_cache.configure()
    assert numba_config.CACHE_DIR == folder == os.environ["NUMBA_CACHE_DIR"]
    assert Path(folder).name == jit_cache.source_key()
    assert _refine._cache._cache_path.startswith(folder)


def test_a_fresh_process_writes_its_cache_there_even_with_numba_imported_first(tmp_path):
    env = dict(os.environ, **{jit_cache.CACHE_ENV: str(tmp_path)})
    env.pop("NUMBA_CACHE_DIR", None)
    code = (
        "import numba\n"
        "from flowtrack.planner.estimation.ekf_kernel import turn_terms\n"
        "import numpy as np\n"
        "turn_terms(0.1)\n"
    )
    subprocess.run([sys.executable, "-c", code], env=env, check=True, timeout=300)
    written = [p.name for p in (tmp_path / jit_cache.source_key()).rglob("*.nbi")]
    assert any(name.startswith("ekf_kernel.turn_terms") for name in written), written


def test_a_new_key_prunes_only_stale_key_folders(tmp_path):
    old = time.time() - (jit_cache.PRUNE_AFTER_DAYS + 1) * 86400.0
    for name in ("0123456789abcdef", "fedcba9876543210", "not-a-key-folder"):
        (tmp_path / name).mkdir()
        os.utime(tmp_path / name, (old, old))
    (tmp_path / "00000000000000aa").mkdir()  # used recently
    assert jit_cache.prune_stale(tmp_path, keep="fedcba9876543210") == ["0123456789abcdef"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["00000000000000aa", "fedcba9876543210", "not-a-key-folder"]
