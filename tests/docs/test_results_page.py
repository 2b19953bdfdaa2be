"""The results pages' measured blocks: a script's block replaces its own markers' content and nothing else, and
every page block names the script that writes it."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
from results_page import PageError, block, preflight, publish, write_block  # noqa: E402

BLOCK = re.compile(r"<!-- measured: ([\w-]+) -->\n(.*?)<!-- /measured: \1 -->", re.S)
REGENERATE = re.compile(r"\*\*Regenerate\*\* `(?:[A-Z]+=\S+ )*(?:\S*python\S* )(benchmarks/\w+\.py)")


def test_a_block_replaces_only_what_is_between_its_markers(tmp_path: Path) -> None:
    page = tmp_path / "p.md"
    page.write_text("# T\n\nprose before\n<!-- measured: a -->\nold table\n<!-- /measured: a -->\nprose after\n"
                    "<!-- measured: b -->\nkept\n<!-- /measured: b -->\n")
    write_block(page, "a", block("| x |\n|---|\n| 1 |", "python benchmarks/x.py --n 2", "a test machine"))
    text = page.read_text()
    assert "old table" not in text and "| 1 |" in text and "`python benchmarks/x.py --n 2`" in text
    assert text.startswith("# T\n\nprose before\n<!-- measured: a -->\n") and "prose after\n" in text
    assert "<!-- measured: b -->\nkept\n<!-- /measured: b -->" in text
    assert re.search(r"\*\*Date\*\* \d{4}-\d\d-\d\d · \*\*commit\*\* `[^`]+` · \*\*machine\*\* a test machine", text)
    write_block(page, "a", block("| y |\n|---|\n| 2 |", "c", "m"))  # again: still one block, the new one
    assert page.read_text().count("<!-- measured: a -->") == 1 and "| 1 |" not in page.read_text()


def test_a_page_without_the_markers_is_refused_by_name(tmp_path: Path) -> None:
    page = tmp_path / "p.md"
    page.write_text("# T\n")
    with pytest.raises(PageError, match="no '<!-- measured: a -->'"):
        write_block(page, "a", "x")
    with pytest.raises(PageError, match="missing.md"):
        write_block(tmp_path / "missing.md", "a", "x")


def test_every_measured_block_is_written_by_the_script_its_note_names() -> None:
    """Each block of docs/results says how to regenerate it, with a script of benchmarks/ that writes that very
    block (its name in the script's source, beside a call of publish or write_block)."""
    blocks = [(p.name, name, inner) for p in sorted((ROOT / "docs" / "results").glob("*.md"))
              for name, inner in BLOCK.findall(p.read_text())]
    assert {(page, name) for page, name, _ in blocks} >= {("faults.md", "campaign"), ("bench.md", "timing")}
    for page, name, inner in blocks:
        m = REGENERATE.search(inner)
        assert m is not None, (page, name, "no 'Regenerate' command naming a benchmarks/ script")
        source = (ROOT / m.group(1)).read_text()
        assert ("write_block(" in source or "publish(" in source) and f'"{name}"' in source, (page, name, m.group(1))


def test_a_script_checks_its_page_before_measuring_and_says_one_line_when_it_cannot_write(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    page = tmp_path / "p.md"
    page.write_text("<!-- measured: a -->\n<!-- /measured: a -->\n")
    assert preflight(page, "a", "x_bench") and not preflight(page, "b", "x_bench")
    assert capsys.readouterr().err.strip().splitlines() == [
        f"x_bench: {page}: no '<!-- measured: b -->' ... '<!-- /measured: b -->' pair (exactly one needed)"]
    assert publish(page, "a", "| t |", "x_bench") and "| t |" in page.read_text()
    assert not publish(tmp_path / "gone.md", "a", "| t |", "x_bench")
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith(f"x_bench: {tmp_path / 'gone.md'}: ")
