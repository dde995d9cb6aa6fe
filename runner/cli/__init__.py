"""The command line: `tt3000` and one module per command."""

from tt3000.runner.cli.app import main

__all__ = ["main"]
