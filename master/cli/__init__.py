"""The command line: ``main`` (robomould) and one module per command."""
