"""The valid inputs the fuzz tests damage, made once per session."""

from __future__ import annotations

import pytest

from tests.fuzz.damage import Bases


@pytest.fixture(scope="session")
def bases(tmp_path_factory) -> Bases:
    return Bases.build(tmp_path_factory.mktemp("fuzz-bases"))
