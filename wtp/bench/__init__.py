"""Benchmarks that print figures (`python -m wtp.bench ...`); not tests."""
