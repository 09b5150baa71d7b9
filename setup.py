"""Build of the compiled inner loops (Cython, pure-Python mode); everything else is in pyproject.toml.

The extensions are optional: without a C compiler the install still succeeds and the
callers run their NumPy code instead (same results, slower).
"""
from glob import glob

from Cython.Build import cythonize
from setuptools import Extension, setup

#: Every module named ``_*kernels.py`` in a package is compiled.
KERNELS = sorted(glob("*/_*kernels.py"))

extensions = cythonize([Extension(path[:-3].replace("/", "."), [path]) for path in KERNELS], language_level=3,
                       build_dir="build")
for ext in extensions:
    ext.optional = True  # a failed compile is a warning (cythonize does not keep this flag)

setup(ext_modules=extensions)
