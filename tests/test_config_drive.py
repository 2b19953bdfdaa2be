"""The drive section: object references, profiles (their keys are the section's defaults), paths made absolute."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from flexrt.config import ObjectRef, from_mapping, load_config, to_mapping
from flexrt.errors import ConfigError

CONTROLLERS = {"c": {"kind": "cfb_paper", "observer": {"design": {}}}}
PROFILES = ("maxon-epos4", "elmo-gold", "nanotec-c5e")


def _cfg(drive: dict, base: Path | None = None):
    return from_mapping({"controllers": CONTROLLERS, "drive": drive}, base=base)


@pytest.mark.parametrize(("text", "ref"), [("0x60E4:1", ObjectRef(0x60E4, 1)), ("0x20A0", ObjectRef(0x20A0, 0)),
                                           (0x6064, ObjectRef(0x6064, 0)), ([0x203B, 1], ObjectRef(0x203B, 1))])
def test_object_references(text, ref: ObjectRef) -> None:
    cfg = _cfg({"link_position": text, "motor_resolution": None})  # 0x6064: the drive's only encoder, no motor one
    assert cfg.drive.link_position == ref
    assert from_mapping(to_mapping(cfg)) == cfg  # the resolved config of a run folder loads back the same


@pytest.mark.parametrize(("value", "message"), [
    ("60E4:1", "drive.link_position: expected an object like '0x60E4:1', got '60E4:1'"),
    ("0x60E4:x", "drive.link_position: expected an object"),
    ("0x0100:0", "drive.link_position: object index must be in 0x1000..0xFFFF"),
    ("0x60E4:256", "drive.link_position: object index must be in 0x1000..0xFFFF and sub-index in 0..255"),
])
def test_bad_object_references_name_the_key(value: str, message: str) -> None:
    with pytest.raises(ConfigError, match="^" + message.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")):
        _cfg({"link_position": value})


def test_a_profile_gives_defaults_the_section_overrides(tmp_path: Path) -> None:
    eds = tmp_path / "drives" / "d.eds"
    eds.parent.mkdir()
    eds.write_text("[FileInfo]\n")
    (tmp_path / "drives" / "p.yaml").write_text(yaml.safe_dump(
        {"eds": "d.eds", "vendor_id": 0x9A, "link_position": "0x20A0:0", "node_id": 5}))
    cfg = _cfg({"profile": "drives/p.yaml", "node_id": 3}, base=tmp_path)
    d = cfg.drive
    assert (d.vendor_id, d.link_position, d.node_id) == (0x9A, ObjectRef(0x20A0, 0), 3)
    assert d.eds == str(eds.resolve())  # relative to the profile file, made absolute
    assert d.profile == str((tmp_path / "drives" / "p.yaml").resolve())
    assert from_mapping(to_mapping(cfg)) == cfg  # loading again (the profile re-read) changes nothing


@pytest.mark.parametrize(("profile", "message"), [
    (None, "drive.profile: cannot read missing.yaml"),
    ("- a list\n", "drive.profile: missing.yaml must be a mapping of drive keys"),
    ("profile: other.yaml\n", "profiles do not nest"),
    ("link_position: 12\n", "drive.link_position: object index must be in 0x1000..0xFFFF"),
])
def test_profile_errors_are_one_line(tmp_path: Path, profile: str | None, message: str) -> None:
    if profile is not None:
        (tmp_path / "missing.yaml").write_text(profile)
    with pytest.raises(ConfigError, match=message.replace(".", r"\.")):
        _cfg({"profile": "missing.yaml"}, base=tmp_path)


@pytest.mark.parametrize("name", PROFILES)
def test_shipped_profiles_load_and_name_no_file(root: Path, name: str) -> None:
    """A shipped profile works from a plain clone: it names no EDS (the drive's file is its user's, or the dictionary
    is learnt over SDO) and no path at all, and says in its comments which vendor file it was written for."""
    drive = {"profile": f"drives/{name}.yaml"}
    if name == "nanotec-c5e":
        drive["torque_constant"] = 0.1  # the motor's, which the profile cannot know
    cfg = _cfg(drive, base=root / "config")
    assert cfg.drive.eds is None
    assert cfg.drive.vendor_id != 0x00000F1E  # not the emulator's identity
    text = (root / "config" / "drives" / f"{name}.yaml").read_text()
    values = yaml.safe_load(text)
    assert "eds" not in values and not any(isinstance(v, str) and "/" in v for v in values.values())
    assert "# Written for " in text and "drive.eds: <path>" in text


def test_a_missing_eds_costs_the_offline_commands_nothing(tmp_path: Path) -> None:
    """drive.eds names the user's file: loading (check, sim, tune) never reads it; bring-up fails in one line."""
    import can

    from flexrt.errors import BringUpError
    from flexrt.master.bringup.session import DriveSession

    cfg = _cfg({"eds": "nowhere.eds"}, base=tmp_path)
    assert cfg.drive.eds == str(tmp_path / "nowhere.eds")
    with pytest.raises(BringUpError, match=r"^bring-up step 'load drive\.eds': no such file: .*nowhere\.eds \(give "):
        DriveSession(cfg, can.Bus(interface="virtual", channel=f"eds-{tmp_path.name}"))


def test_rated_current_scale_needs_the_torque_constant(root: Path) -> None:
    with pytest.raises(ConfigError, match=r"^drive\.torque_constant: torque_scale: rated_current needs"):
        _cfg({"profile": "drives/nanotec-c5e.yaml"}, base=root / "config")


def test_load_config_resolves_against_the_config_folder(tmp_path: Path, root: Path) -> None:
    text = (root / "config" / "default.yaml").read_text().replace(
        "drive:\n", f"drive:\n  profile: {root / 'config' / 'drives' / 'elmo-gold.yaml'}\n", 1)
    path = tmp_path / "elmo.yaml"
    path.write_text(text)
    cfg = load_config(path)
    assert cfg.drive.link_position == ObjectRef(0x20A0, 0) and cfg.drive.eds is None
    path.write_text(text.replace("drive:\n", "drive:\n  eds: mine/gold.dcf\n", 1))
    assert load_config(path).drive.eds == str(tmp_path / "mine" / "gold.dcf")  # the user's file, by the config


def test_sdo_writes_are_checked() -> None:
    w = _cfg({"sdo": [{"object": "0x6076", "value": 1000, "size": 4}]}).drive.sdo[0]
    assert (w.object, w.value, w.size, w.signed) == (ObjectRef(0x6076, 0), 1000, 4, False)
    with pytest.raises(ConfigError, match=r"^drive\.sdo\[0\]\.value: 70000 does not fit in 16 bits"):
        _cfg({"sdo": [{"object": "0x6072", "value": 70000, "size": 2}]})
    with pytest.raises(ConfigError, match=r"^drive\.sdo\[0\]\.size: must be 1, 2 or 4 bytes"):
        _cfg({"sdo": [{"object": "0x6072", "value": 7, "size": 3}]})
