"""Sub-commands of the ``dualrate`` CLI, one module each (see :mod:`dualrate.cli`)."""
