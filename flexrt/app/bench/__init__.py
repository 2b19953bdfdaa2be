"""The bench (``flexrt hil``): bus, emulator and controller started, stopped, and the run folder finished.
"""
