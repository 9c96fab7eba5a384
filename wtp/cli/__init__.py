"""The `wtp` command: one module per sub-command. `main` is the console script (and `python -m wtp.cli`)."""

__all__ = ["app", "main"]


def main() -> None:
    """Run the `wtp` command, with its standard streams open and one-line signals while it starts (wtp.cli.startup)."""
    from wtp.cli.startup import lines_on_signals_while_starting, standard_streams_open

    standard_streams_open()
    lines_on_signals_while_starting()
    _typer_app()()


def _typer_app():
    """The typer app of wtp.cli.app, bound as this package's `app` (as `from wtp.cli import app` gave before)."""
    from wtp.cli.app import app

    # importing the submodule wtp.cli.app bound the name `app` here to that module; the command is meant
    globals()["app"] = app
    return app


def __getattr__(name: str):
    if name == "app":  # imported on demand, so that `main` sets its handlers before typer is imported
        return _typer_app()
    raise AttributeError(f"module 'wtp.cli' has no attribute {name!r}")
