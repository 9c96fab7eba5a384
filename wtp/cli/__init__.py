"""The `wtp` command: one module per sub-command."""

from wtp.cli.app import app

__all__ = ["app"]
