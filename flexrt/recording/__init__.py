"""The flight recorder's files: append-only streams of fixed-size rows, readable after the writer was killed.

:mod:`~flexrt.recording.stream` is the format (a self-describing header, then whole rows of a numpy structured
dtype); :mod:`~flexrt.recording.plant` the emulated drive's row, shared by the emulator that writes it and the
tooling that reads a run folder (which never imports the emulator).
"""
