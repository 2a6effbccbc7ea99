"""A Dask worker plugin that warms each worker's kernels once, when it joins a batch's cluster.

A worker on a machine whose numba cache is cold compiles for a minute or more on its first run;
with :class:`WarmupPlugin` registered (flowtrack.sim.batch.engines does so for ``--dask``) each
worker runs flowtrack.sim.tools.warmup.warm_up (point-mass: the planner's kernels, the vehicle's,
the metrics') before its first task, into its machine's cache folder (flowtrack.planner.jit_cache),
and a worker whose cache is warm just loads them.  Workers that join later get it too.

The cache travels with the plugin: :func:`client_pack` packs the client's own kernel cache
(flowtrack.sim.tools.kernel_pack; kernels compiled for a portable CPU target, so a pack is
valid on other machines of the architecture), and each worker unpacks it before its warm-up, so a
new worker machine loads the kernels the client compiled instead of compiling them again.  A
worker whose kernel sources, numba, Python or CPU target differ from the client's keeps its own
cache and compiles (the reason goes to its log).
"""

from __future__ import annotations

from distributed.diagnostics.plugin import WorkerPlugin

PLUGIN_NAME = "flowtrack-warmup"


class WarmupPlugin(WorkerPlugin):
    """Warm a worker's kernels in its setup (off its event loop, so it keeps answering the
    scheduler during a cold compile); the worker's numba thread count is set first, as for its
    tasks (flowtrack.sim.batch.worker.one_thread_per_worker)."""

    name = PLUGIN_NAME

    def __init__(self, pack: bytes | None = None) -> None:
        self.pack = pack

    async def setup(self, worker) -> None:
        import asyncio

        await asyncio.get_running_loop().run_in_executor(None, _warm, self.pack)


def client_pack() -> bytes | None:
    """The client's kernel cache as a pack, or None when it holds no flowtrack kernel yet."""
    from flowtrack.sim.tools.kernel_pack import pack_bytes

    data, info = pack_bytes()
    return data if info.files else None


def _warm(pack: bytes | None = None) -> None:
    """The warm-up is an optimisation: when it fails the worker stays in the batch and compiles
    on its first run instead (the reason goes to the worker's log, one line)."""
    import logging

    from flowtrack.sim.batch.worker import one_line, one_thread_per_worker
    from flowtrack.sim.tools.warmup import warm_up

    one_thread_per_worker()
    log = logging.getLogger("flowtrack.dask_warmup")
    if pack:
        from flowtrack.sim.tools.kernel_pack import unpack_bytes

        try:
            unpack_bytes(pack, source="the client's kernel pack")
        except ValueError as exc:  # another kernel version or CPU target: compile here instead
            log.warning("flowtrack kernel pack not used on this worker: %s", one_line(str(exc)))
    try:
        warm_up(models=("point-mass",))
    except Exception as exc:  # any failure: skip the warm-up, never the worker
        log.warning("flowtrack warm-up skipped on this worker: %s: %s", type(exc).__name__, one_line(str(exc)))
