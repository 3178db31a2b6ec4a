"""Build of the one C extension, sim_backend._cplant (the simulator's inner loop).

Everything else about the package is in pyproject.toml. The source's SHA-256 is compiled in so
sim_backend.native can refuse a build that no longer matches the checkout (an editable install
does not rebuild by itself when _cplant.c changes; `make` does).

The extension is optional: without a C compiler the install still succeeds and the simulator
falls back to the slow pure-Python reference kernel, with a warning at run time.
"""

import hashlib
from pathlib import Path

from setuptools import Extension, setup

SRC = Path("sim_backend") / "_cplant.c"
DIGEST = hashlib.sha256((Path(__file__).resolve().parent / SRC).read_bytes()).hexdigest()

setup(
    ext_modules=[
        Extension(
            "sim_backend._cplant",
            sources=[str(SRC)],
            define_macros=[("CPLANT_SOURCE_SHA256", f'"{DIGEST}"')],
            # -ffp-contract=off: no fused multiply-add, so results match the Python reference
            # (and each other) on aarch64 companion computers as on x86-64.
            extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math"],
            libraries=["m"],
            optional=True,
        )
    ],
)
