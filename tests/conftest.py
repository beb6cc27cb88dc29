"""Shared fixtures; the builders they use live in tests/builders.py (imported explicitly)."""

from __future__ import annotations

import pytest
from builders import disordered_fcc


@pytest.fixture
def fcc_disordered():
    return disordered_fcc()
