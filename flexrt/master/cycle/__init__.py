"""The control cycle on raw frames: read the sample, update the law, write the command.

The rule of this room: count in the cycle. Nothing here raises from the middle of a cycle or does SDO.
"""
