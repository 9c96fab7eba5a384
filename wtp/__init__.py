"""wtp: walk-through programming workbench for a simulated KUKA LWR 4+ with a compensated tool."""

__version__ = "0.1.0"
"""wtp's version, written only here (pyproject.toml reads it; recordings and reports carry it)."""
