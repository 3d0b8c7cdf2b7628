"""Fixtures shared by several test files.

Helpers (frame builders, plants, harnesses) live in :mod:`tests.helpers` and are imported one
way, ``from tests.helpers.NAME import ...``; no test imports another test module and none edits
``sys.path``. What several files need as set-up is a fixture here.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers.make_logs import DATA


@pytest.fixture(scope="session")
def recorded_logs() -> Path:
    """The folder of the committed sample logs (``powertrain_1s.{blf,asc,log}``; regenerate
    with ``python -m tests.helpers.make_logs``). Read-only: copy a file before damaging it."""
    return DATA
