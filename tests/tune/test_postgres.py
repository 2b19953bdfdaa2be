"""Two workers, two real processes, one study on a real PostgreSQL server that the test starts itself
(tests/tune/postgres.py): the cluster setup of the README's "Tuning". Skipped, with the reason, only when no
server can be started here."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.tune import postgres
from tests.tune.test_workers import two_workers


@pytest.fixture(scope="module")
def postgres_url() -> Iterator[str]:
    try:
        with postgres.start() as url:
            yield url
    except postgres.Unavailable as e:
        pytest.skip(f"no PostgreSQL server here: {e}")


def test_two_processes_share_a_postgresql_study(tiny_config: Path, tmp_path: Path, postgres_url: str) -> None:
    two_workers(tiny_config, postgres_url, tmp_path)
    # the heartbeat is on (a killed worker's trial is failed after the grace period)
    from flexrt.tune.storage import open_storage

    assert open_storage(postgres_url).get_heartbeat_interval() == 30
