"""The docs' generated references hold the code to its own documentation: every config key has a description (its
``#:`` doc comment), every command option its help, every record field its line; the internal link check finds a
broken link. The site itself is built by scripts/docs (warnings as errors), which these checks back."""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "docs" / "_ext"))

configref = pytest.importorskip("configref", reason="the docs extra is not installed (scripts/docs installs it)")
flexrt_docs = importlib.import_module("flexrt_docs")
checklinks = importlib.import_module("checklinks")


def test_every_config_key_has_a_description() -> None:
    missing = configref.missing_descriptions()
    assert not missing, f"{len(missing)} config keys without a #: description: {', '.join(missing)}"


def test_the_key_walk_reaches_every_section_and_its_bounds() -> None:
    keys = {k.path: k for k in configref.config_keys()}
    for path in ("rate_hz", "drive.link_position", "controllers.*.observer.design.radius",
                 "supervision.position_limits", "faults.schedule[*].stall.duration", "plant.drive_train.damping",
                 "tune.kappa", "margins.spread"):
        assert path in keys, path
    assert keys["rate_hz"].bound == "[1, 20000] Hz" and keys["rate_hz"].default == "1000"
    assert keys["controllers.*.observer.design.radius"].bound.endswith("rad/s")
    assert keys["drive.link_position"].default == "0x60E4:1"


def test_a_description_is_read_from_the_doc_comment_and_its_unit_from_brackets(tmp_path, monkeypatch) -> None:
    (tmp_path / "docmod.py").write_text(
        "from dataclasses import dataclass\n\n\n@dataclass(frozen=True)\nclass Section:\n"
        "    #: [s] time after enable over which the command is ramped in\n    ramp: float = 0.0\n"
        "    bare: int = 1  # a plain comment is no description\n"
        "    trailing: int = 2  #: the trailing form\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    mod = importlib.import_module("docmod")
    keys = {k.path: k for k in configref.config_keys(mod.Section)}
    assert keys["ramp"].unit == "s" and keys["ramp"].description.startswith("[s] time after enable")
    assert keys["bare"].description == ""
    assert keys["trailing"].description == "the trailing form"


def _options(parser: argparse.ArgumentParser) -> list[tuple[str, str]]:
    out = list(flexrt_docs.option_rows(parser))
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                out += [(f"{sub.prog} {name}", text) for name, text in _options(sub)]
    return out


@pytest.mark.parametrize("factory", ["flexrt.cli:build_parser", "emulator.__main__:_parser"])
def test_every_command_option_has_help(factory: str) -> None:
    module, _, func = factory.partition(":")
    rows = _options(getattr(importlib.import_module(module), func)())
    assert len(rows) >= 6
    missing = [name for name, text in rows if not text or text == argparse.SUPPRESS]
    assert not missing, f"options without help: {missing}"


def test_removing_an_options_help_is_caught(caplog) -> None:
    from flexrt.cli import build_parser

    parser = build_parser()
    sim = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices["sim"]
    next(a for a in sim._actions if "--seed" in a.option_strings).help = None
    rows = dict(flexrt_docs.option_rows(sim))
    assert rows["--seed SEED"] == ""
    # a warning: under -W the site's build fails
    assert "flexrt sim: the argument --seed SEED has no help" in caplog.text


def test_every_record_field_has_its_line() -> None:
    records = importlib.import_module("flexrt.master.records")
    table = flexrt_docs._field_table(records.__doc__)
    assert set(records.ROW.names) <= set(table), set(records.ROW.names) - set(table)
    assert table["sample_to_command_us"][0] == "us"
    assert table["sample_offset_us"][1].endswith("if no step ran on a sample")


def test_the_link_check_finds_a_broken_link_and_anchor(tmp_path) -> None:
    (tmp_path / "index.html").write_text('<a href="a.html#here">a</a><a href="a.html#gone">x</a><a href="b.html">b</a>'
                                         '<a href="https://example.org/">out</a>')
    (tmp_path / "a.html").write_text('<h1 id="here">a</h1>')
    broken = checklinks.broken_links(tmp_path)
    assert broken == ["index.html: a.html#gone: no such anchor", "index.html: b.html: no such file"]
