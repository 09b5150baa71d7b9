"""Fixtures of the end-to-end tests (see ``e2e_harness``)."""
from __future__ import annotations

from collections.abc import Iterator

import pytest

from e2e_harness import Processes


@pytest.fixture(scope="module")
def processes(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Processes]:
    """Everything a test module starts; all of it is stopped when the module ends."""
    procs = Processes(tmp_path_factory.mktemp("e2e"))
    try:
        yield procs
    finally:
        procs.close()
