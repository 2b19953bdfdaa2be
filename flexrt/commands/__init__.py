"""CLI subcommands: each module defines ``register(subparsers)`` adding its parser with ``func=handler``.

A handler validates all of its input first (config file, flags, output folder: one line and exit 2 on any
problem) and imports the modules that do the work only then, so that a bad input is refused in a fraction of a
second, before any process, bus or run folder exists; the parser itself imports nothing heavy.
"""
