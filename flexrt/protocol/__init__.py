"""CiA 301 and CiA 402 facts, the frame codec and the object dictionary: shared by the master and the emulated drive."""
