"""The package version: a base module every layer may import (the top package re-exports it)."""

__version__ = "0.1.0"
