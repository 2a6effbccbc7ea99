from flowtrack.planner.jit_cache import configure as _configure_jit_cache

_configure_jit_cache()  # numba's cache folder keyed on the kernel sources, before sim's kernels decorate
