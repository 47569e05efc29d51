"""Sub-commands of the ``fasjax`` command line (one module each)."""
