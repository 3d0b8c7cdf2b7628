"""The package version: a base module every layer may import (the top package re-exports it)."""

#: The dls-can release (PEP 440), also the wheel's version and the model manifest's.
__version__ = "0.1.0"
