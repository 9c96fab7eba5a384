"""`python -m wtp.cli` runs the `wtp` command."""

from wtp.cli import main

main()
