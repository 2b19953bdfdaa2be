"""Orchestration: ``flexrt run`` (the controller against a drive), ``flexrt hil`` (the bench), the bench report."""
