"""``flexrt probe CONFIG``: read the drive's identity, modes, scales, timing, fault state and PDO fit over SDO
uploads only (no NMT command, no SDO download, no SYNC), and say whether CONFIG would bring it up.

Exit 0: it would; exit 2: it would not, one reason a line (on stderr; in the JSON's ``reasons`` with ``--json``).
No answer from the drive: one line, non-zero exit.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from flexrt.commands.busargs import add_bus_options, bus_of
from flexrt.config import load_config
from flexrt.config.overrides import check_flag

EXIT_WOULD_NOT_COME_UP = 2


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("probe", help="read the drive over SDO (read-only) and check CONFIG against it",
                              description=__doc__)
    p.add_argument("config", help="run configuration (YAML)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--bitrate", type=float, default=None,
                   help="CAN bitrate for the bus load [bit/s] (default 1e6)")
    add_bus_options(p)
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    check_flag(args.bitrate, "[1000, 1e7] bit/s", "--bitrate")
    from flexrt.app.probe import probe_bus  # once the input is valid (commands/__init__.py)

    report = probe_bus(cfg, bus_of(cfg.bus, args), **({} if args.bitrate is None else {"bitrate": args.bitrate}))
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print_report(report)
        for reason in report["reasons"]:
            print(f"flexrt probe: {reason}", file=sys.stderr)
    return 0 if report["ok"] else EXIT_WOULD_NOT_COME_UP


def _hex(v: int | None, width: int = 8) -> str:
    return "absent" if v is None else f"0x{v:0{width}X}"


def _or_absent(v: object, unit: str = "") -> str:
    return "absent" if v is None else f"{v:g}{unit}" if isinstance(v, float) else f"{v}{unit}"


def print_report(r: dict[str, Any]) -> None:
    """The report as text: one line per topic, then the notes and the drive: snippet."""
    i, m, t, f, tm, load = r["identity"], r["modes"], r["torque_scale"], r["fault"], r["timing"], r["bus_load"]
    print(f"flexrt probe: node {r['node_id']} on {r.get('bus', '?')}" + (f", dictionary {r['eds']}" if r["eds"]
                                                                        else ", dictionary learnt over SDO"))
    print(f"  identity      device type {_hex(i['device_type'])}, vendor {_hex(i['vendor_id'])}, product "
          f"{_hex(i['product_code'])}, revision {_hex(i['revision'])}, serial {_hex(i['serial'])}")
    print(f"  modes         0x6502 {_hex(m['supported'])}: CST {'yes' if m['cst'] else 'NO'}")
    extra = f" ({t['rated_current_mA']} mA x {t['torque_constant']} N m/A)" if t["kind"] == "rated_current" else ""
    extra += f", peak current {t['peak_current_mA']} mA" if t.get("peak_current_mA") is not None else ""
    print(f"  torque scale  {t['kind']} {t['object']}: {t['found_mNm']} mN m{extra}, configured "
          f"{t['configured_mNm']}")
    for which, res in r["resolutions"].items():
        found = "not read" if res["object"] is None else f"{res['object']}: {_or_absent(res['found'], ' counts/rev')}"
        print(f"  {which:<5} enc.    {found}, configured {res['configured']}")
    print(f"  timing        0x60C2 {_or_absent(tm['interpolation_period_s'], ' s')}, 0x1006 "
          f"{_or_absent(tm['sync_period_us'], ' us')}, 0x1019 {_or_absent(tm['sync_counter'])} (configured period "
          f"{tm['configured_period_s']:g} s)")
    history = "absent" if f["history"] is None else ", ".join(f["history"]) or "empty"
    print(f"  state         statusword {_hex(f['statusword'], 4)} ({f['state']}), 0x603F "
          f"{_or_absent(f['error_code_text'])}, 0x1001 {_hex(f['error_register'], 2)}, 0x1003 {history}")
    for p in r["pdos"]:
        entries = ", ".join(f"{e['object']}{' (link)' if e['link'] else ''} {'ok' if e['ok'] else 'NO'}"
                            for e in p["entries"])
        print(f"  {p['name']:<13} 0x{p['cob_id']:03X} {p['bits']} bits: {entries}")
    print(f"  bus load      {load['frames']} frames/cycle at {load['rate_hz']:g} Hz on {load['bitrate']:g} bit/s: "
          f"{100 * load['load']:.1f} % ({100 * load['load_worst_case']:.1f} % worst-case stuffing)")
    for note in r["notes"]:
        print(f"  note: {note}")
    print("  " + r["yaml"].rstrip("\n").replace("\n", "\n  "))
    print("flexrt probe: " + ("this config would bring the drive up" if r["ok"] else
                              f"this config would not bring the drive up ({len(r['reasons'])} reason"
                              f"{'' if len(r['reasons']) == 1 else 's'})"))
