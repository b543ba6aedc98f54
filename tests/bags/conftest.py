"""Fixtures for the bag tests: short snap-start bags made once per session."""
from __future__ import annotations

from pathlib import Path

import pytest
from .bag_helpers import SHORT

from ros_driveline.bag import make_bag


@pytest.fixture(scope="session")
def bag_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("bags")


@pytest.fixture(scope="session")
def short_bag(bag_dir) -> Path:
    """A freshly made short snap-start bag (read-only: copy it before changing it)."""
    p = bag_dir / "short_snap"
    make_bag(p, SHORT)
    return p


