"""The lockstep rig of the loop tests, as a fixture: ``rig_factory(cfg, ...)`` builds :class:`Rig` s, closed after."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from tests.support.rig import Rig


@pytest.fixture
def rig_factory() -> Iterator[Callable[..., Rig]]:
    rigs: list[Rig] = []

    def make(*args: object, **kw: object) -> Rig:
        r = Rig(*args, **kw)  # type: ignore[arg-type]
        rigs.append(r)
        return r

    yield make
    for r in rigs:
        r.close()
