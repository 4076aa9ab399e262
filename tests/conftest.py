"""Session set-up: build every model FMU once (incremental, so cheap when up to date)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session", autouse=True)
def built_fmus() -> list:
    from codegen.build import build_fmus

    return build_fmus(None)
