"""Only the optional compiled kernel of the tlog reader; everything else is in pyproject.toml.

optional=True: without a working C compiler the build warns and goes on, and the reader uses its
numpy reference (companion/wire/reader.py), which computes the same result.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "companion.wire._kernel",
            ["companion/wire/_kernel.c"],
            optional=True,
        )
    ]
)
