"""The CANopen master: bring-up, PDO mapping, the control cycle (read -> update -> write), watchdogs, records."""
