"""CLI sub-commands; one module per command (see :mod:`cyclerkit.cli`)."""
