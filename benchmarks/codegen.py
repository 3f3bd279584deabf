"""Is the CPU code SIMD? Count vector and scalar floating-point instructions in the compiled
kernels, from the object files Warp caches, with ``objdump`` (binutils; absent: no counts).

An x86 instruction on packed singles/doubles (``vmulps``, ``vfmadd231pd`` on xmm/ymm/zmm
registers) works on 4 to 16 lanes at once; its scalar twin (``vmulss``) on one. A loop the
vectoriser took shows many packed instructions; one it refused shows none.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import warp as wp

_ARITH = r"v?(?:mul|add|sub|div|fmadd\d*|fmsub\d*|fnmadd\d*|fnmsub\d*|sqrt|min|max)"
PACKED = re.compile(rf"\s{_ARITH}p[sd]\s")
SCALAR = re.compile(rf"\s{_ARITH}s[sd]\s")


def object_file(kernel) -> Path | None:
    """The cached CPU object file of ``kernel``'s module (loaded beforehand), if any."""
    module = kernel.module
    objects = []
    try:
        # the cache folder is named for the module hash of the block size it was built with
        for _device, block_dim in module.execs:
            folder = Path(wp.config.kernel_cache_dir) / module.get_module_identifier(block_dim=block_dim)
            objects += sorted(folder.glob("*.o"))
    except Exception:  # Warp internals differ: report no counts rather than fail the run
        return None
    return objects[0] if objects else None


def count(path: Path | None) -> dict | None:
    """{"packed": n, "scalar": n} floating-point instructions in an object file, or None."""
    tool = shutil.which("objdump")
    if path is None or tool is None:
        return None
    text = subprocess.run([tool, "-d", "--no-show-raw-insn", str(path)], capture_output=True, text=True).stdout
    return {"packed": len(PACKED.findall(text)), "scalar": len(SCALAR.findall(text))}
