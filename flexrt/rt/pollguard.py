"""The guard that owns the "idle by polling" PM QoS setting: it sets it, and puts it back when its owner goes.

``python -m flexrt.rt.pollguard PATH_TEMPLATE CPU...`` sets each CPU's ``pm_qos_resume_latency_us`` (the template
with ``{}`` for the CPU number) to "n/a", prints ``set CPU`` or ``refused CPU REASON`` per CPU and then ``ready``,
and blocks reading its stdin. End of file there (the owner closed the pipe, or died: SIGKILL included) puts each
CPU's value found at start back, prints ``restored`` and exits 0. It ignores SIGINT, SIGTERM and SIGHUP (it runs in
a session of its own): the owner's death, not a signal to its process group, ends it, so the restore always runs.

A sysfs value, unlike ``/dev/cpu_dma_latency`` (a request that lasts while its file is open), stays as written
when its writer dies; the process that wrote it must outlive the bench to put it back, hence this process.
"""

from __future__ import annotations

import contextlib
import signal
import sys

NO_IDLE = "n/a"  # this file's word for "no resume latency tolerated": the CPU idles by polling


def main(argv: list[str]) -> int:
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, signal.SIG_IGN)
    template, cpus = argv[0], [int(c) for c in argv[1:]]
    done: list[tuple[str, str]] = []
    for cpu in cpus:
        path = template.format(cpu)
        try:
            with open(path) as fh:
                before = fh.read().strip()
            with open(path, "w") as fh:
                fh.write(NO_IDLE)
        except OSError as e:
            print(f"refused {cpu} {path}: {e.strerror or e}", flush=True)
            continue
        done.append((path, before))
        print(f"set {cpu}", flush=True)
    print("ready", flush=True)
    try:
        sys.stdin.buffer.read()  # until the owner closes it or dies
    finally:
        for path, before in reversed(done):
            try:
                with open(path, "w") as fh:
                    fh.write(before)
            except OSError as e:
                _say(f"not restored {path}: {e.strerror or e}")
        _say("restored")
    return 0


def _say(line: str) -> None:
    """A line to the owner, who may be gone (a broken pipe is no reason to skip the rest of the restore)."""
    with contextlib.suppress(OSError):
        print(line, flush=True)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
