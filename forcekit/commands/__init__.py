"""Sub-commands of ``forcekit``, one module per group."""
