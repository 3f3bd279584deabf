"""Building kernels on first use, once, from any thread."""

import functools
import threading

# One lock for every factory: Warp's module registry is global. Two threads building the same
# kernel at once would make two Kernel objects for one "unique" module, and Warp would then fail
# to find one of them among the module's kernel hashes (KeyError, seen with two Dask threads).
_lock = threading.RLock()


def kernel_factory(build):
    """Cache ``build(*args)`` like ``functools.cache``, but build each key exactly once."""
    cache: dict = {}

    @functools.wraps(build)
    def get(*args):
        kernel = cache.get(args)
        if kernel is None:
            with _lock:
                kernel = cache.get(args)
                if kernel is None:
                    kernel = cache[args] = build(*args)
        return kernel

    return get
