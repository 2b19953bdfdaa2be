"""A run's recording: the flight recorder's streams the real-time processes append to, and the run's MCAP.

:mod:`~flexrt.recording.stream` is the processes' append-only format (a self-describing header, then whole rows of a
numpy structured dtype): what the control loop and the emulated drive hand the kernel with one ``write``, readable
after the writer was killed; :mod:`~flexrt.recording.plant` the emulated drive's row, shared by the emulator that
writes it and the tooling that reads a run folder (which never imports the emulator).

The run's recording is ``run.mcap`` (:mod:`~flexrt.recording.mcaprun`: the channels, their ROS 2 schemas,
:mod:`~flexrt.recording.cdr` their encoding), written as the run goes by the recorder process
(:mod:`~flexrt.recording.recorder`) that follows the streams and the bus log (:mod:`~flexrt.recording.tail`); it
also serves the live view (:mod:`~flexrt.recording.live`), which :mod:`~flexrt.recording.replay` feeds from a file.
"""
