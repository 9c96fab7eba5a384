"""The `wtp` command: one module per sub-command. `main` is the console script (and `python -m wtp.cli`)."""

__all__ = ["app", "main"]


def main() -> None:
    """Run the `wtp` command, with one-line signals while it starts (wtp.cli.startup)."""
    from wtp.cli.startup import lines_on_signals_while_starting

    lines_on_signals_while_starting()
    from wtp.cli.app import app

    app()


def __getattr__(name: str):
    if name == "app":  # imported on demand, so that `main` sets its handlers before typer is imported
        from wtp.cli.app import app

        return app
    raise AttributeError(f"module 'wtp.cli' has no attribute {name!r}")
