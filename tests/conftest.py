"""Shared fixtures of the test suite."""

from __future__ import annotations

import pytest

from rigsim.config import RigConfig, load_rig_config


@pytest.fixture(scope="session")
def rig_cfg() -> RigConfig:
    """The default rig description (assets/rig.toml), loaded and validated once per session."""
    return load_rig_config()
