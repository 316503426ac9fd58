"""Shared fixtures of the test suite."""

from __future__ import annotations

from pathlib import Path

import pytest

from rigsim.config import RigConfig, load_rig_config


@pytest.fixture(scope="session")
def rig_cfg() -> RigConfig:
    """The default rig description (assets/rig.toml), loaded and validated once per session."""
    return load_rig_config()


# what must not share the machine's two cores with another test of the same CPU priority: real
# processes on the bus, the 1 kHz loops' wall clock, the browser. make test runs the browser
# tests alone (software WebGL: beside the offline tests the page missed its interactivity
# budget and every browser test xfailed), then the other serial ones one at a time with the
# rest beside them at nice 19
_BROWSER = (
    Path(__file__).parent / "console" / "test_browser.py",
    Path(__file__).parent / "console" / "test_console_authority.py",
)
_SERIAL = (Path(__file__).parent / "controller" / "runtime", *_BROWSER)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        path = Path(item.path)
        if any(path == s or s in path.parents for s in _SERIAL):
            item.add_marker(pytest.mark.serial)
        if path in _BROWSER:
            item.add_marker(pytest.mark.browser)
