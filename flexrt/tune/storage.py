"""Where a study lives: an Optuna storage from a ``--storage`` URL, every failure one line.

- a plain path (the default: ``study.log`` inside ``--out``): Optuna's JournalStorage on a file, appended under its
  lock (an atomic symlink), so that local processes (``--workers N``) and machines sharing a network file system
  can share it; with a heartbeat (:mod:`flexrt.tune.liveness`), so that a killed worker's trial is failed: at
  once when it ran on this machine, otherwise after the grace period;
- ``sqlite:///PATH``: Optuna's RDBStorage on SQLite (one machine; no heartbeat: a killed worker's trial stays
  RUNNING);
- ``postgresql://USER:PASSWORD@HOST:PORT/DB`` (or ``mysql+pymysql://...``): RDBStorage on a database server, the
  cluster setup; workers record Optuna's heartbeat, so a trial of a killed worker is failed after the grace period;
- ``grpc://HOST:PORT``: Optuna's gRPC storage proxy (``optuna.storages.run_grpc_proxy_server`` in front of one of
  the above), for many workers without a database connection each (needs ``grpcio``).
"""

from __future__ import annotations

import re
import time
import warnings
from pathlib import Path
from typing import Any

from flexrt.errors import FlexrtError

HEARTBEAT_S = 30  # workers' heartbeat period [s] (journal and database servers)
GRACE_S = 120  # a RUNNING trial without a heartbeat for this long is failed (its worker died)
RETRIES = 2  # a trial failed so (its worker died) is queued again with the same design, at most this often: a
# design that kills its worker each time is not tried forever
CREATE_RETRIES = 5


class StorageError(FlexrtError):
    """The study's storage could not be opened; the message names the URL (without its password)."""

    exit_code = 2


def redact(url: str) -> str:
    """``url`` with the password of ``scheme://user:password@host`` replaced by ``***``."""
    return re.sub(r"^([a-z0-9+]+://[^:/@]*:)[^@]*@", r"\1***@", url)


def open_storage(url: str) -> Any:
    """The Optuna storage for ``url`` (see the module docstring); StorageError ``--storage ...: why`` otherwise."""

    label = f"--storage {redact(url)}"
    scheme = re.match(r"^([A-Za-z][A-Za-z0-9+.-]*)://", url)
    try:
        if scheme is None:
            from optuna.storages.journal import JournalFileBackend

            path = Path(url)
            if path.is_dir():
                raise StorageError(f"{label}: is a folder (give a file, e.g. {path / 'study.log'})")
            if not path.parent.is_dir():
                raise StorageError(f"{label}: no folder {path.parent}")
            from flexrt.tune.liveness import HeartbeatJournalStorage

            return HeartbeatJournalStorage(JournalFileBackend(str(path)), HEARTBEAT_S, GRACE_S, _retry())
        name = scheme.group(1).lower()
        if name == "grpc":
            return _grpc(url, label)
        if name.split("+")[0] not in ("sqlite", "postgresql", "mysql"):
            raise StorageError(f"{label}: unknown scheme {name!r} (a file path, sqlite:///, postgresql://, "
                               "mysql:// or grpc://)")
        return _rdb(url, name)
    except StorageError:
        raise
    except ImportError as e:
        cause = e.__cause__ if isinstance(e.__cause__, ImportError) else e
        module = f"the Python module {cause.name!r}" if cause.name else "its database driver"
        raise StorageError(f"{label}: needs {module} (pip install it)") from None
    except Exception as e:  # noqa: BLE001 - SQLAlchemy's and the drivers' errors have no common base to name
        raise StorageError(f"{label}: cannot open ({_first_line(e)})") from None


def _rdb(url: str, scheme: str) -> Any:
    """RDBStorage; when two workers start on a new database at once, the second's table creation collides with
    the first's (a unique or "already exists" error): it opens the tables the first made, on a retry."""
    import optuna
    import sqlalchemy.exc

    heartbeat = {} if scheme.startswith("sqlite") else {"heartbeat_interval": HEARTBEAT_S, "grace_period": GRACE_S,
                                                        "heartbeat_stale_trial_callback": _retry()}
    for attempt in range(CREATE_RETRIES):
        try:
            with warnings.catch_warnings():  # the heartbeat is "experimental" (since Optuna 2.9)
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                storage = optuna.storages.RDBStorage(url, engine_kwargs={"pool_pre_ping": True}, **heartbeat)
            if scheme.startswith("sqlite"):
                _serialised(storage.engine)
            return storage
        except (sqlalchemy.exc.IntegrityError, sqlalchemy.exc.ProgrammingError, sqlalchemy.exc.OperationalError) as e:
            collided = isinstance(e, sqlalchemy.exc.IntegrityError) or "already exists" in str(e)
            if not collided or attempt == CREATE_RETRIES - 1:
                raise
            time.sleep(0.2 * (attempt + 1))
    raise AssertionError("unreachable")


def _serialised(engine: Any) -> None:
    """Every transaction on this SQLite engine takes the database's write lock when it begins (``BEGIN
    IMMEDIATE``). Python's sqlite3 runs a transaction's first SELECT outside it, so two processes could both read
    an enqueued trial as WAITING and both take it (Optuna's pop of the trial queue reads, then writes): CI saw two
    workers run the same start point, the second failing with "Cannot tell a COMPLETE trial". Connections opened
    before (the tables' creation) are closed, so that every connection from now on has the hooks."""
    from sqlalchemy import event

    @event.listens_for(engine, "connect")
    def _connect(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None  # the driver's own implicit BEGIN off: the hook below begins

    @event.listens_for(engine, "begin")
    def _begin(connection: Any) -> None:
        connection.exec_driver_sql("BEGIN IMMEDIATE")

    engine.dispose()


def _retry() -> Any:
    """The stale-trial callback: a dead worker's trial is queued again (WAITING, the same parameters; its system
    attribute ``failed_trial`` names the first try), so that a resumed study runs the design it lost."""
    from flexrt.tune.liveness import RetryStale

    return RetryStale(RETRIES)


def _grpc(url: str, label: str) -> Any:
    m = re.fullmatch(r"grpc://([^:/]+):(\d{1,5})/?", url)
    if m is None:
        raise StorageError(f"{label}: expected grpc://HOST:PORT")
    from optuna.storages import GrpcStorageProxy

    return GrpcStorageProxy(host=m.group(1), port=int(m.group(2)))


def _first_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return (text[0] if text else type(e).__name__)[:300]
