"""signals.batch layer."""
