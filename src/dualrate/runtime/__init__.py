"""Real-time UDP runtime: protocol, nodes over sockets, the impairment relay."""
