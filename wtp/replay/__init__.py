"""Re-timing the significant poses (TOPP-RA, Ruckig, recorded) and replaying them."""
