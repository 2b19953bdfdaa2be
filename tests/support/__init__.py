"""Test support shared by every tier: one fake clock, one config factory, one lockstep bus, the stand-in law, and
the emulated drive's lockstep bench."""
