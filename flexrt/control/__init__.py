"""Observer (ILO, eq. 7), command filters and the control laws, written once for scalar and array backends."""
