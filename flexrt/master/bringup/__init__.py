"""Bring-up of a CiA 402 drive over SDO and NMT (canopen): checks, parameters, PDO mapping, release.

The rule of this room: raise at set-up. Nothing here runs in the control cycle.
"""
