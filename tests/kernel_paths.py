"""One computation on both paths of a compiled kernel module, for the ``*_kernels`` tests."""
import pytest


def needs_compiled(module):
    """A mark that skips a test module when ``module`` was not compiled."""
    return pytest.mark.skipif(not module.COMPILED, reason="the compiled kernels are not built")


def both_paths(monkeypatch, module, fn):
    """``fn()`` with ``module.COMPILED`` off (the NumPy or Python code), then on (the kernels)."""
    monkeypatch.setattr(module, "COMPILED", False)
    reference = fn()
    monkeypatch.setattr(module, "COMPILED", True)
    return reference, fn()
