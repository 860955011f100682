"""The ``drake-vrb`` command line: ``cli`` dispatches to one module per command."""
