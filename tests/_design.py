"""Helpers of the design tests (not a test module)."""

from __future__ import annotations

import pytest

from bayesgran.design.plan import read_candidates
from bayesgran.errors import SceneError


def refused_key(tmp_path, adapter, text: str) -> str:
    """The key a SceneError names when ``adapter`` reads the candidates file ``text``
    (the test fails if the file is accepted)."""
    path = tmp_path / "cands.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(SceneError) as err:
        read_candidates(path, adapter)
    return err.value.key
