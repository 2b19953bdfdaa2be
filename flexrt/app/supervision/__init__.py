"""Supervision of the bench's processes: signals, process groups, claims, causes of an end, host stalls.
"""
