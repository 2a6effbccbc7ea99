"""Where numba's on-disk cache of flowtrack's kernels lives: one folder per version of the kernel
sources, so a cached kernel is never stale.

numba's own cache index notices a change in the file a cached function is defined in, but not a
change in a kernel it calls from another module (the optimiser's rollout inlines the IFDS of
planner/avoidance/ifds.py, for instance), so an edit of a callee used to leave callers' cached
machine code in force until ``make clean-jit``.  Here every kernel's cache goes into

    $FLOWTRACK_NUMBA_CACHE/<key>         (default ~/.cache/flowtrack/numba/<key>)

where ``<key>`` is a SHA-256 over every source file that holds or feeds jitted code
(:func:`kernel_sources`: planner/**/*.py, sim/world/clearance.py and closed_form.py, sim/vehicles/pointmass.py), the numba
version and the Python version.  Any edit of any of those files gives a new, empty folder, so
the kernels compile afresh; the older folders stay for other checkouts, until a new key finds
them unused for :data:`PRUNE_AFTER_DAYS` days (``make clean-jit`` removes them all).

:func:`configure` must run before the first ``@njit(cache=True)`` decorates: numba chooses a
function's cache folder when it decorates.  flowtrack/planner/__init__.py and
flowtrack/sim/__init__.py call it first thing, so every importer of a kernel (the CLI, batch
process-pool and Dask workers, pytest-xdist workers, the tests' reference kernels) gets it; it
also exports NUMBA_CACHE_DIR, so numba keeps it when it re-reads its environment.

The folder travels: a copy of it is valid on another checkout, install path or machine of the
same architecture (flowtrack.sim.tools.kernel_pack packs and unpacks it; a Dask batch ships the
client's to its workers).  Two settings make that so:

- :class:`PackageCacheLocator` files each flowtrack kernel under its package's dotted name
  (``<key>/flowtrack.planner.avoidance/``) instead of numba's hash of the absolute source folder;
  numba's own freshness stamp is already a hash of the source file's bytes;
- :func:`target_cpu`: kernels are compiled for a named CPU level (:data:`PORTABLE_X86`, or
  ``generic`` on an x86-64 CPU below it) with no host-specific features, instead of this
  machine's exact CPU model and feature list, which numba stores in every cache entry and must
  match when it loads one.  ``FLOWTRACK_NUMBA_TARGET=host`` restores numba's default (the
  cache then holds for this CPU model only); an explicit ``NUMBA_CPU_NAME`` is left alone.
"""

from __future__ import annotations

import hashlib
import os
import platform
import re
import shutil
import sys
import time
from pathlib import Path

import numba.core.config as numba_config
from numba.core.caching import UserProvidedCacheLocator

CACHE_ENV = "FLOWTRACK_NUMBA_CACHE"
"""Environment variable: the folder the per-key cache folders go in (default ~/.cache/flowtrack/numba)."""

PACKAGE_ROOT = Path(__file__).resolve().parent.parent
"""The flowtrack package folder (the repository's top level in an editable install)."""

SIM_KERNEL_FILES = ("sim/world/clearance.py", "sim/world/closed_form.py", "sim/vehicles/pointmass.py")
"""The modules outside planner/ that define jitted functions (tests/planner/test_jit_cache.py checks the list)."""


PRUNE_AFTER_DAYS = 14
"""A key's folder unused this long is removed when a new key's folder is made (each process
marks its folder used; a folder is about 12 MB)."""

_KEY = re.compile(r"[0-9a-f]{16}")


def kernel_sources(root: Path = PACKAGE_ROOT) -> list[Path]:
    """Every source file whose text the compiled kernels depend on, in a fixed order."""
    files = sorted((root / "planner").rglob("*.py"))
    files += [root / name for name in SIM_KERNEL_FILES]
    return [f for f in files if f.is_file()]


def source_key(root: Path = PACKAGE_ROOT) -> str:
    """A 16-hex-digit key of the kernel sources under ``root`` (their paths relative to it and
    their bytes), numba's version and Python's version."""
    import numba

    h = hashlib.sha256(f"numba {numba.__version__} python {sys.version}\0".encode())
    for f in kernel_sources(root):
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def cache_root() -> Path:
    """The folder holding one cache folder per key ($FLOWTRACK_NUMBA_CACHE or ~/.cache/flowtrack/numba)."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "flowtrack" / "numba"


def cache_dir(root: Path = PACKAGE_ROOT) -> Path:
    """The cache folder of the kernels under ``root``: :func:`cache_root` / :func:`source_key`."""
    return cache_root() / source_key(root)


TARGET_ENV = "FLOWTRACK_NUMBA_TARGET"
"""Environment variable: ``portable`` (the default: :func:`target_cpu`) or ``host`` (numba's
default, code for this machine's CPU model and features)."""

PORTABLE_X86 = "x86-64-v3"
"""The CPU level of portable x86-64 code: AVX2, FMA, BMI1/2 (Intel since 2013, AMD since 2015)."""

X86_64_V3_FEATURES = ("avx", "avx2", "bmi", "bmi2", "f16c", "fma", "lzcnt", "movbe", "xsave")
"""What a host needs for :data:`PORTABLE_X86` code (LLVM's feature names)."""


def target_cpu(choice: str | None = None, machine: str | None = None, features: str | None = None) -> str | None:
    """The CPU name flowtrack's kernels compile for, or None for numba's own choice (the host).

    ``choice`` defaults to $FLOWTRACK_NUMBA_TARGET (``portable``), ``machine`` to this one's
    architecture and ``features`` to llvmlite's host feature string (``+avx2,-avx512f,...``).
    """
    choice = os.environ.get(TARGET_ENV, "portable") if choice is None else choice
    if choice not in ("portable", "host"):
        raise ValueError(f"{TARGET_ENV}={choice!r}: expected 'portable' or 'host'")
    machine = platform.machine() if machine is None else machine
    if choice == "host" or machine.lower() not in ("x86_64", "amd64"):
        return None
    if features is None:
        import llvmlite.binding as ll

        features = ll.get_host_cpu_features().flatten()
    have = {f[1:] for f in features.split(",") if f.startswith("+")}
    return PORTABLE_X86 if have.issuperset(X86_64_V3_FEATURES) else "generic"


LOCATORS = "UserProvidedCacheLocator,InTreeCacheLocator,UserWideCacheLocator,IPythonCacheLocator,ZipCacheLocator"
"""numba's own cache locators, in numba's order, tried after :class:`PackageCacheLocator`."""


class PackageCacheLocator(UserProvidedCacheLocator):
    """Files a flowtrack kernel's cache under ``$NUMBA_CACHE_DIR/<its package's dotted name>``,
    the same on every checkout and machine (numba's own locator there hashes the absolute path
    of the source folder).  Functions outside flowtrack go to numba's locators."""

    def __init__(self, py_func, py_file):
        super().__init__(py_func, py_file)
        package = py_func.__module__.rpartition(".")[0]
        self._cache_path = os.path.join(getattr(numba_config, "CACHE_DIR"), package)

    @classmethod
    def from_function(cls, py_func, py_file):
        if not str(getattr(py_func, "__module__", "")).startswith("flowtrack."):
            return None
        return super().from_function(py_func, py_file)


_configured: str | None = None


def configure() -> str:
    """Point numba's cache at :func:`cache_dir` (once per process; before any kernel decorates).

    Returns the folder.  Sets ``numba.config.CACHE_DIR`` and exports ``NUMBA_CACHE_DIR`` (numba
    re-reads its environment before each compile and when a NUMBA_ variable changes).
    """
    global _configured
    if _configured is None:
        folder = cache_dir()
        _mark_used(folder)
        _configured = str(folder)
        _export("CACHE_DIR", _configured)
        _set_locators()
        _set_target()
    return _configured


def _export(name: str, value: str) -> None:
    """Set numba's setting ``name`` in this process and export it as ``NUMBA_<name>`` (numba
    re-reads its environment before each compile; child processes inherit it)."""
    os.environ[f"NUMBA_{name}"] = value
    setattr(numba_config, name, value)


def _set_locators() -> None:
    """Put :class:`PackageCacheLocator` first in numba's locators (kept in the environment too:
    numba re-reads it, and child processes inherit it)."""
    ours = f"{__name__}.PackageCacheLocator"
    current = os.environ.get("NUMBA_CACHE_LOCATOR_CLASSES") or LOCATORS
    if not current.startswith(ours):
        current = f"{ours},{current}"
    _export("CACHE_LOCATOR_CLASSES", current)


def _set_target() -> None:
    """Compile for :func:`target_cpu` (no host feature list) unless NUMBA_CPU_NAME is set."""
    if os.environ.get("NUMBA_CPU_NAME"):
        return
    cpu = target_cpu()
    if cpu is not None:
        _export("CPU_NAME", cpu)
        _export("CPU_FEATURES", "")


def _mark_used(folder: Path) -> None:
    """Create ``folder`` or mark it used now; a new one prunes its stale siblings."""
    new = not folder.is_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        os.utime(folder)
    except OSError:  # a read-only cache: numba falls back as it would for any unwritable folder
        return
    if new:
        prune_stale(folder.parent, keep=folder.name)


def prune_stale(root: Path, keep: str, days: float = PRUNE_AFTER_DAYS) -> list[str]:
    """Remove the key folders under ``root`` (16 hex digits; nothing else) other than ``keep``
    not marked used for ``days`` days.  Returns the names removed."""
    cutoff = time.time() - days * 86400.0
    removed = []
    for entry in root.iterdir():
        try:
            stale = (
                entry.name != keep and _KEY.fullmatch(entry.name) and entry.is_dir() and entry.stat().st_mtime < cutoff
            )
        except OSError:
            continue
        if stale:
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry.name)
    return removed
