"""What every layer of the package shares, below them all: optional dependencies
(extras.py), argument checks (validate.py), atomic file writes (files.py)."""
