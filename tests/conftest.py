from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

# one BLAS thread, as the flexrt command sets (flexrt/cli.py): OpenBLAS's threads on small matrices cost ~50x on a
# busy 2-core host (the margins' matrix exponentials)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT
