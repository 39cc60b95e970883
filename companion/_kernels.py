"""The optional compiled kernels (C extensions that setup.py builds when a compiler is there).

Each one sits beside the numpy code it replaces, which stays the reference it is tested equal to
and the fallback when it is not built. COMPANION_KERNEL=numpy in the environment forces the
numpy references everywhere (benchmarks, tests, a suspected kernel bug); Kernel.use switches one
of them in code.
"""

from __future__ import annotations

import importlib
import os

ENV = "COMPANION_KERNEL"


class Kernel:
    """One compiled module: .module is None when not built; .on says whether it is used."""

    def __init__(self, module_name: str, functions: tuple[str, ...]) -> None:
        try:
            self.module = importlib.import_module(module_name)
        except ImportError:
            self.module = None
        # a stale build (a checkout whose .c gained a function since its last build_ext) counts
        # as not built: the numpy references run, and tests/test_wire_kernel.py says to rebuild
        if self.module is not None and not all(hasattr(self.module, f) for f in functions):
            self.module = None
        self.on = self.module is not None and os.environ.get(ENV, "").lower() != "numpy"

    @property
    def available(self) -> bool:
        return self.module is not None

    def use(self, on: bool) -> bool:
        """Use the kernel (True) or the numpy reference (False) from now on, in every thread;
        returns the previous choice. Asking for a kernel that is not built raises."""
        if on and self.module is None:
            raise RuntimeError("the compiled kernel is not built (pip install -e . with a C compiler)")
        prev, self.on = self.on, bool(on)
        return prev
