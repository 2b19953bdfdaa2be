"""Real-time process support: the periodic timer and the process set-up (scheduler, CPU affinity, PM QoS, gc)."""
