"""The fault campaign: rows, injection, measurement and the table (``flexrt faults``).
"""
