"""Camera plugins."""
