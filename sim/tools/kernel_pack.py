"""A travelling cache: numba's compiled flowtrack kernels packed into one file, unpacked elsewhere.

    flowtrack warmup --export kernels.zip   # compile (or load) here, then pack this machine's cache
    flowtrack warmup --import kernels.zip   # another checkout or machine: unpack, then load

The pack holds the cache folder of flowtrack.planner.jit_cache (``<root>/<key>/``: one ``.nbi``
index and ``.nbc`` object per kernel specialisation, in a folder per package: ``flowtrack.planner.avoidance/``) and a
manifest: the key of the kernel sources, numba's and Python's versions, the CPU target and the
architecture.  A pack whose manifest does not match this process is refused with the mismatch
named, since numba could not use any of it.  Inside the matching folder numba still checks each
entry against the function's source bytes and the CPU target, so an unpacked entry is used only
where it is valid.  A Dask batch ships the client's pack to each worker this way
(flowtrack.sim.batch.dask_warmup).
"""

from __future__ import annotations

import io
import json
import platform
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

MANIFEST = "flowtrack-kernels.json"
"""The manifest's name inside a pack."""

SUFFIXES = (".nbi", ".nbc")
"""The files of numba's cache: an index per function, an object per specialisation."""


class PackMismatch(ValueError):
    """A pack made for other kernel sources, numba, Python, CPU target or architecture."""


@dataclass(frozen=True, slots=True)
class PackInfo:
    """What a pack holds: its manifest and the number of cache files."""

    manifest: dict
    files: int


def manifest() -> dict:
    """This process's kernel cache identity (what a pack must match to be of use here)."""
    import numba
    import numba.core.config as numba_config

    from flowtrack.planner.jit_cache import configure, source_key

    configure()
    return {
        "key": source_key(),
        "numba": numba.__version__,
        "python": f"{sys.version_info[0]}.{sys.version_info[1]}{getattr(sys, 'abiflags', '')}",
        "cpu": getattr(numba_config, "CPU_NAME", None) or "host",
        "machine": platform.machine(),
    }


def pack_bytes(folder: Path | None = None) -> tuple[bytes, PackInfo]:
    """The cache ``folder`` (default: this process's, flowtrack.planner.jit_cache.configure)
    as a zip archive in memory, with this process's manifest."""
    from flowtrack.planner.jit_cache import configure

    folder = Path(configure()) if folder is None else folder
    info = manifest()
    files = sorted(p for p in folder.glob("flowtrack.*/*") if p.is_file() and p.suffix in SUFFIXES)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        zf.writestr(MANIFEST, json.dumps(info, indent=1, sort_keys=True))
        for f in files:
            zf.write(f, f.relative_to(folder).as_posix())
    return buffer.getvalue(), PackInfo(info, len(files))


def unpack_bytes(data: bytes, folder: Path | None = None, source: str = "the pack") -> PackInfo:
    """Unpack ``data`` (from :func:`pack_bytes`) into the cache ``folder`` (default: this
    process's).  Raises :class:`PackMismatch` naming ``source`` and the first field that
    differs from this process's :func:`manifest`, or ValueError for a file that is not a pack."""
    from flowtrack.planner.jit_cache import configure

    folder = Path(configure()) if folder is None else folder
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile as exc:
        raise ValueError(f"{source}: not a flowtrack kernel pack ({exc})") from None
    with zf:
        try:
            theirs = json.loads(zf.read(MANIFEST))
        except KeyError:
            raise ValueError(f"{source}: not a flowtrack kernel pack (no {MANIFEST})") from None
        ours = manifest()
        for field, value in ours.items():
            if theirs.get(field) != value:
                raise PackMismatch(
                    f"{source}: packed for {field} {theirs.get(field)!r}, this process has {value!r}; "
                    "its kernels cannot be used here (run `flowtrack warmup` to compile them)"
                )
        members = [m for m in zf.namelist() if m != MANIFEST]
        for name in members:
            _check_member(name, source)
        for name in members:
            target = folder.joinpath(*PurePosixPath(name).parts)
            target.parent.mkdir(parents=True, exist_ok=True)
            partial = target.with_name(target.name + ".part")
            partial.write_bytes(zf.read(name))
            partial.replace(target)  # atomic: a process loading the cache never reads half a file
    return PackInfo(theirs, len(members))


def _check_member(name: str, source: str) -> None:
    parts = PurePosixPath(name).parts
    if len(parts) != 2 or not parts[0].startswith("flowtrack.") or ".." in parts or Path(name).suffix not in SUFFIXES:
        raise ValueError(
            f"{source}: unexpected member {name!r} (a pack holds flowtrack.<package>/<file>.nbi|.nbc only)"
        )


def export_pack(path: Path) -> PackInfo:
    """Write this process's kernel cache to ``path`` (:func:`pack_bytes`)."""
    data, info = pack_bytes()
    path.write_bytes(data)
    return info


def import_pack(path: Path) -> PackInfo:
    """Unpack the pack at ``path`` into this process's kernel cache (:func:`unpack_bytes`)."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the kernel pack ({exc.strerror or exc})") from None
    return unpack_bytes(data, source=str(path))
