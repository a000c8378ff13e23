"""The core tests' shared fixture: the CLI and run store see only the fake algorithms."""

import pytest
from core_fakes import install


@pytest.fixture
def fake(monkeypatch):
    return install(monkeypatch)["fake"]
