"""The figures README.md ("Results") and the docs site quote are what their commands compute.

Each quoted number must be the computed value rounded to the digits it shows; the list of figures, and how each
is computed, is ``benchmarks/reference_figures.py``. The 200-plant Monte Carlo figures (~12 s) are only looked
up here (their text must still be there); ``python benchmarks/reference_figures.py`` recomputes them too.
"""

from __future__ import annotations

import pytest

from benchmarks.reference_figures import FIGURES, Figure, Sources, agrees, compare, quoted


@pytest.fixture(scope="module")
def sources(root, default_runs, paper_runs, section5_metrics) -> Sources:
    return Sources(root, default_runs=default_runs, paper_runs=paper_runs, section5_metrics=section5_metrics)


@pytest.mark.parametrize("fig", FIGURES, ids=[f.name for f in FIGURES])
def test_quoted_figures_are_what_the_commands_compute(fig: Figure, sources: Sources, root) -> None:
    if fig.slow:
        assert quoted(root, fig)  # the quote is there; benchmarks/reference_figures.py recomputes it
        return
    drifted = [(text, value) for text, value, ok in compare(fig, sources, root) if not ok]
    assert not drifted, f"{fig.doc} quotes {drifted} (quoted, computed) for {fig.name}: correct the figures"


def test_agreement_is_rounding_to_the_digits_shown() -> None:
    assert agrees("4.82", 4.816635) and not agrees("4.81", 4.816635)
    assert agrees("0.0950", 0.094998) and not agrees("0.095", 0.0956)
    assert agrees("140", 140.22) and agrees("1445", 1444.55) and not agrees("1444", 1444.55)
    assert agrees("5e6", 5.23e6) and not agrees("5e6", 5.6e6)
    assert agrees("stable", "stable") and not agrees("stable", "unstable")
    assert not agrees("4.82", float("nan"))
