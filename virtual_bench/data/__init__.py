"""Recorded drive cycles used by the bench (see NOTICE.md for their licence)."""
