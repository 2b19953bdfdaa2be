"""The keys of time-stamped samples: sensing.timestamps, sensing.stamp_error_us, sensing.latch_jitter and
emulator.latch_delay are validated at load, each error one line naming its key."""

from __future__ import annotations

from typing import Any

import pytest

from flexrt.errors import ConfigError
from tests.support.config import make_config

WALL = {"clock": "wall"}


@pytest.mark.parametrize(
    ("sections", "message"),
    [
        ({"sensing": {"timestamps": "sync_kernel"}, "emulator": WALL}, "sensing.timestamps: "),
        ({"sensing": {"stamp_error_us": -1.0}}, "sensing.stamp_error_us: must be in [0, 500] us, got -1.0"),
        ({"sensing": {"latch_jitter": {"kind": "uniform", "low_us": 80.0, "high_us": 20.0}}},
         "sensing.latch_jitter.high_us: needs low_us <= high_us, got [80, 20] us"),
        ({"sensing": {"latch_jitter": {"kind": "normal", "std_us": 900.0}}},
         "sensing.latch_jitter.std_us: must be in [0, 500] us, got 900.0"),
        ({"sensing": {"latch_jitter": {"kind": "gaussian"}}}, "sensing.latch_jitter.kind: "),
        ({"emulator": {"latch_delay": {"kind": "uniform"}}}, "emulator.latch_delay: needs emulator.clock: wall"),
        ({"emulator": {**WALL, "latch_delay": {"kind": "uniform", "high_us": 501.0}}},
         "emulator.latch_delay.high_us: must be in [0, 500] us, got 501.0"),
    ],
)
def test_bad_values_name_the_key(sections: dict[str, Any], message: str) -> None:
    emulator = sections.pop("emulator", None)
    with pytest.raises(ConfigError) as e:
        make_config(emulator=emulator, **sections)
    assert str(e.value).startswith(message) and "\n" not in str(e.value)


def test_good_values_load() -> None:
    cfg = make_config(emulator={**WALL, "latch_delay": {"kind": "uniform", "low_us": 0.0, "high_us": 100.0}},
                      sensing={"timestamps": "sync_echo", "stamp_error_us": 3.0,
                               "latch_jitter": {"kind": "normal", "mean_us": 16.0, "std_us": 25.0, "seed": 2}})
    assert cfg.sensing.timestamps == "sync_echo" and cfg.sensing.latch_jitter.std_us == 25.0
    assert cfg.emulator.latch_delay.kind == "uniform"


def test_against_the_emulators_sync_clock_the_controller_uses_no_stamps() -> None:
    """The sync clock's plant latches on the k T grid however late the SYNC: a stamp would correct an error the
    samples do not have, so the stamps configured are not used there (the default config's sync_echo included),
    and bench and offline stay equal bit for bit. On the wall clock (and on a real drive) they are."""
    from flexrt.master.cycle.stamps import stamp_mode

    for source in ("sync_send", "sync_echo", "drive"):
        layout = {"pdo_layout": "compact_stamped"} if source == "drive" else {}
        sync = make_config(sensing={"timestamps": source}, drive=layout)
        assert sync.emulator.clock == "sync" and stamp_mode(sync) == "none"
        wall = make_config(emulator=WALL, sensing={"timestamps": source}, drive=layout)
        assert stamp_mode(wall) == source
