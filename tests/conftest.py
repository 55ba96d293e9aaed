"""Fixtures every test module may use by name (pytest finds them here)."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture
def single_thread():
    """One intra-op thread for the test: these models are tiny, and on a loaded 2-core machine
    OpenMP threads spinning against each other make a 15 ms step take half a second."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
