"""Plant I/O over OPC UA: the local side's client (:mod:`dualrate.runtime.opcua.client`)
and a digital twin server (:mod:`dualrate.runtime.opcua.twin`) that runs the scenario's
plant behind the documented nodes (docs/runtime.md, "Plant I/O over OPC UA"). Both use
asyncua; this package is imported only when a command needs it, so that ``dualrate --help``
does not load asyncua.
"""
