"""Running many scenarios: teach -> replay -> report --check in parallel processes."""
