"""Compiled inner loops (Cython, pure-Python mode); see companion/_kernels.py for the pattern."""
from __future__ import annotations

import cython

#: True in the compiled module, False when this file runs as plain Python.
COMPILED = cython.compiled
