"""Build hook for the one optional C extension; all metadata is in pyproject.toml.

``cdis_toolkit._segmentator`` holds the loops of the ScanNet Segmentator (vertex normals,
edge weights, union-find) compiled ahead of time, so that ``cdis superpoints`` runs without
importing numba. It is optional: where no C compiler is available the install still succeeds
and the numpy / numba versions of the same loops are used instead. No fused multiply-add
(``-ffp-contract=off``), so the float32 results equal theirs bit for bit.
"""

import sys

from setuptools import Extension, setup

FLAGS = [] if sys.platform == "win32" else ["-ffp-contract=off"]

setup(ext_modules=[Extension("cdis_toolkit._segmentator", ["cdis_toolkit/_segmentator.c"],
                             extra_compile_args=FLAGS, optional=True)])
