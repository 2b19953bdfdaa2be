"""The flexible-joint plant (eq. 1-2), references and disturbances: one model for sim, design and emulator."""
