"""Only the optional compiled kernels; everything else is in pyproject.toml.

companion/wire/_kernel.c: the tlog reader's frame scan and row decode (reference:
companion/wire/reader.py); companion/detect/_kernel.c: the integer sums of the detector's block
moments and its trapezoid low-pass (references: companion/detect/stats.py);
companion/solve/_kernel.c: the per-hop sums of the segment statistics (reference:
companion/solve/segment.py); companion/stream/_kernel.c: the ingestion's columns and the turn
integrator's per-block rotation vectors (references: companion/stream/imu.py, turn.py). optional=True:
without a working C compiler the build warns and goes on, and the numpy references, which
compute the same results, run instead.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension("companion.wire._kernel", ["companion/wire/_kernel.c"], optional=True),
        Extension("companion.detect._kernel", ["companion/detect/_kernel.c"], optional=True),
        Extension("companion.solve._kernel", ["companion/solve/_kernel.c"], optional=True),
        Extension("companion.stream._kernel", ["companion/stream/_kernel.c"], optional=True),
    ]
)
