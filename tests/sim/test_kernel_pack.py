"""The travelling kernel cache (flowtrack.sim.tools.kernel_pack, flowtrack.planner.jit_cache): a
pack made in one cache folder loads, without compiling, in another checkout at another path;
a pack for other kernel sources or another CPU target is refused with the reason."""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from flowtrack.planner import jit_cache
from flowtrack.sim.tools import kernel_pack
from flowtrack.sim.tools.cli import main

ROOT = jit_cache.PACKAGE_ROOT

_KERNEL_RUN = (
    "import json\n"
    "from flowtrack.planner.estimation.ekf_kernel import turn_terms\n"
    "import flowtrack\n"
    "turn_terms(0.1)\n"
    "s = turn_terms.stats\n"
    "print(json.dumps({'file': flowtrack.__file__, 'misses': sum(s.cache_misses.values()), "
    "'hits': sum(s.cache_hits.values())}))\n"
)


def _run_kernel(env: dict, cwd: Path) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", _KERNEL_RUN], env=env, cwd=cwd, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def _fresh_env(cache_root: Path, **extra: str) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    return dict(env, **{jit_cache.CACHE_ENV: str(cache_root)}, **extra)


def test_a_pack_loads_in_another_checkout_at_another_path_without_compiling(tmp_path):
    first = _run_kernel(_fresh_env(tmp_path / "here"), cwd=tmp_path)
    assert (first["misses"], first["hits"]) == (1, 0)  # compiled into the empty folder
    data, info = kernel_pack.pack_bytes(tmp_path / "here" / jit_cache.source_key())
    assert info.files >= 2 and info.manifest["key"] == jit_cache.source_key()

    # Another checkout of the same sources, elsewhere on disk, with its own (new) cache root.
    copy = tmp_path / "elsewhere" / "flowtrack"
    for part in ("__init__.py", "planner", "sim", "gym"):
        src = ROOT / part
        if src.is_dir():
            shutil.copytree(src, copy / part, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            copy.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, copy / part)
    assert jit_cache.source_key(copy) == jit_cache.source_key()
    kernel_pack.unpack_bytes(data, tmp_path / "there" / jit_cache.source_key())
    env = _fresh_env(tmp_path / "there", PYTHONPATH=str(copy.parent))
    second = _run_kernel(env, cwd=tmp_path)
    assert Path(second["file"]).parent == copy  # the copy ran, not this checkout
    assert (second["misses"], second["hits"]) == (0, 1), "the travelled kernel was compiled again"


def _pack_with(manifest: dict, members: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as zf:
        zf.writestr(kernel_pack.MANIFEST, json.dumps(manifest))
        for name, data in members.items():
            zf.writestr(name, data)
    return buffer.getvalue()


def test_a_pack_for_other_kernel_sources_or_cpu_is_refused_with_the_field(tmp_path):
    ours = kernel_pack.manifest()
    member = {"flowtrack.planner.avoidance/ifds.ifds_velocity-12.py311.nbi": b"x"}
    with pytest.raises(kernel_pack.PackMismatch, match=r"k\.zip: packed for key '0000000000000000', this process has"):
        kernel_pack.unpack_bytes(_pack_with(dict(ours, key="0" * 16), member), tmp_path, source="k.zip")
    with pytest.raises(kernel_pack.PackMismatch, match="packed for cpu 'generic-arm'"):
        kernel_pack.unpack_bytes(_pack_with(dict(ours, cpu="generic-arm"), member), tmp_path, source="k.zip")
    assert not any(tmp_path.iterdir()), "a refused pack wrote files"
    kernel_pack.unpack_bytes(_pack_with(ours, member), tmp_path, source="k.zip")
    assert (tmp_path / "flowtrack.planner.avoidance" / "ifds.ifds_velocity-12.py311.nbi").read_bytes() == b"x"


@pytest.mark.parametrize(
    "name", ["../evil.nbi", "flowtrack.planner/../../evil.nbi", "flowtrack.planner/run.py", "other.pkg/f.nbi", "a.nbi"]
)
def test_a_member_outside_the_cache_layout_is_refused(tmp_path, name):
    bad = _pack_with(kernel_pack.manifest(), {name: b"x"})
    with pytest.raises(ValueError, match="unexpected member"):
        kernel_pack.unpack_bytes(bad, tmp_path, source="k.zip")
    assert not any(tmp_path.iterdir())


def test_the_command_names_a_file_that_is_not_a_pack(tmp_path, capsys):
    junk = tmp_path / "junk.zip"
    junk.write_text("not a zip")
    assert main(["warmup", "--import", str(junk)]) == 2
    assert (
        capsys.readouterr().err.strip()
        == f"flowtrack warmup: {junk}: not a flowtrack kernel pack (File is not a zip file)"
    )
    assert main(["warmup", "--import", str(tmp_path / "missing.zip")]) == 2
    assert "missing.zip: cannot read the kernel pack (No such file or directory)" in capsys.readouterr().err


def test_kernels_file_under_their_package_name_in_the_keyed_folder():
    from flowtrack.sim.world.clearance import _refine  # private on purpose: any cached kernel of this process

    folder = jit_cache.configure()
    assert _refine._cache._cache_path == os.path.join(folder, "flowtrack.sim.world")


@pytest.mark.parametrize(
    ("choice", "machine", "features", "cpu"),
    [
        ("portable", "x86_64", "+avx,+avx2,+bmi,+bmi2,+f16c,+fma,+lzcnt,+movbe,+xsave,-avx512f", "x86-64-v3"),
        ("portable", "x86_64", "+avx,-avx2,+bmi,+bmi2,+f16c,+fma,+lzcnt,+movbe,+xsave", "generic"),
        ("portable", "aarch64", "+neon", None),
        ("host", "x86_64", "+avx2", None),
    ],
)
def test_the_cpu_target(choice, machine, features, cpu):
    assert jit_cache.target_cpu(choice, machine, features) == cpu


def test_an_unknown_target_is_refused_by_name():
    with pytest.raises(ValueError, match=r"FLOWTRACK_NUMBA_TARGET='native': expected 'portable' or 'host'"):
        jit_cache.target_cpu("native", "x86_64", "")


def test_a_dask_worker_unpacks_the_clients_pack_before_its_warm_up(tmp_path, monkeypatch, caplog):
    import logging

    from flowtrack.sim.batch import dask_warmup
    from flowtrack.sim.tools import warmup

    folder = Path(jit_cache.configure())
    name = "flowtrack.planner.avoidance/test_pack.probe-1.py311.nbi"
    seen = []
    monkeypatch.setattr(warmup, "warm_up", lambda models: seen.append((folder / name).read_bytes()))
    try:
        dask_warmup._warm(_pack_with(kernel_pack.manifest(), {name: b"probe"}))  # private on purpose: the plugin's body
        assert seen == [b"probe"], "the warm-up ran before the pack was unpacked"
        with caplog.at_level(logging.WARNING, logger="flowtrack.dask_warmup"):
            dask_warmup._warm(_pack_with(dict(kernel_pack.manifest(), numba="0.1"), {name: b"other"}))
        assert seen == [b"probe", b"probe"]  # refused, and the warm-up still ran
        assert [r.getMessage() for r in caplog.records] == [
            "flowtrack kernel pack not used on this worker: the client's kernel pack: packed for numba '0.1', "
            f"this process has {kernel_pack.manifest()['numba']!r}; its kernels cannot be used here "
            "(run `flowtrack warmup` to compile them)"
        ]
    finally:
        (folder / name).unlink(missing_ok=True)


def test_a_zip_without_the_manifest_is_not_a_pack(tmp_path):
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as zf:
        zf.writestr("flowtrack.planner.avoidance/ifds.f-1.py311.nbi", b"x")
    with pytest.raises(ValueError) as caught:
        kernel_pack.unpack_bytes(buffer.getvalue(), tmp_path, source="k.zip")
    assert str(caught.value) == f"k.zip: not a flowtrack kernel pack (no {kernel_pack.MANIFEST})"
    assert not any(tmp_path.iterdir())
