"""Real-time UDP runtime: protocol, impairment relay, remote and local processes."""
