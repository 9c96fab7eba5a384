"""`python -m wtp.cli` runs the `wtp` command."""

from wtp.cli.app import app

app()
