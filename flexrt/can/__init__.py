"""CANopen / CiA 402 side of the controller: frame codec, drive profile constants, bring-up and the cycle."""
