"""dualrate."""
