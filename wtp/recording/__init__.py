"""MCAP recordings: channels, the per-tick writer, recovery and the reader."""
