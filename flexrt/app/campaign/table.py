"""The fault campaign's table (Markdown): one line per row of :func:`flexrt.app.campaign.runner.run_campaign`'s results.

Columns: fault | detected at cycle (after the fault's cycle, with the bound) | reaction (the one-line message) |
torque at stop (the drive's rows: when its applied torque reached 0 after the reaction, or the controller's last
command where the drive process is dead or frozen) | records complete (readable to within 100 ms of the fault) |
no orphan | verdict.
"""

from __future__ import annotations

from typing import Any

HEADER = ("fault", "detected at cycle", "reaction", "torque at stop", "records complete", "no orphan", "verdict")
MESSAGE_WIDTH = 110  # characters of the reaction's message kept in the table
NOT_DETECTED = 20  # [cycles] without a bound, a missed or late sample counted later than this is not the fault's


def _detected(r: dict[str, Any]) -> str:
    n, bound = r.get("detected_at_cycle"), r.get("bound")
    by = "drive " if "drive <=" in r.get("expect", "") else ""
    if bound is None:  # the controller cannot tell: a counted event long after is another one
        return "not detected" if n is None or n > NOT_DETECTED else f"{n} (counted)"
    if n is None:
        return f"never (<= {bound})"
    return f"{by}{n}" + (f" (<= {bound})" if bound is not None else "")


def _reaction(r: dict[str, Any]) -> str:
    m = r["measured"]
    if r.get("completed"):
        return f"rode through: completed, {r.get('missed')} missed, {r.get('late_frames')} late"
    text = (r.get("reaction") or "-").replace("|", "/").replace("\n", " ")
    drive = m.get("drive_reaction")
    if drive and drive not in text:  # the drive first where it is the one that must react
        text = f"{drive}; controller: {text}" if "drive <=" in r.get("expect", "") else f"{text}; {drive}"
    return text if len(text) <= MESSAGE_WIDTH else text[: MESSAGE_WIDTH - 3] + "..."


def _torque(r: dict[str, Any]) -> str:
    m = r["measured"]
    if "torque_zero_after_ms" in m:
        z, after = m["torque_zero_after_ms"], m["torque_after_zero"]
        if z is None:
            return f"not 0 (up to {after:.3f} N m)"
        when = "after the final stop" if r.get("completed") else "after the reaction"
        return f"0 {z:g} ms {when}" + (f", then {after:.3f} N m" if after else "")
    if not r.get("completed") and m.get("last_command") is not None and "emulator" in r["name"]:
        return f"drive process down; last command {m['last_command']:+.3f} N m"
    return "-"


def _records(r: dict[str, Any]) -> str:
    m = r["measured"]
    if m.get("records_ok"):
        return "yes" + (" (from stream)" if m.get("records_from") == "records.stream" else "")
    return (f"no (records end {m.get('records_end_before_fault_ms')} ms, drive rows "
            f"{m.get('drive_end_before_fault_ms')} ms before the fault)")


def table(results: list[dict[str, Any]]) -> str:
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    for r in results:
        orphans = r["measured"].get("survivors")
        fail = "**FAIL**: " + "; ".join(r["why"])
        verdict = {"pass": "**pass**", "interrupted": "interrupted"}.get(r["verdict"], fail)
        cells = (f"{r['name']}", _detected(r), _reaction(r), _torque(r), _records(r),
                 "yes" if not orphans else "no: " + ", ".join(orphans), verdict)
        lines.append("| " + " | ".join(c.replace("|", "/") for c in cells) + " |")
    return "\n".join(lines)
