"""occrisk: wire models and Python client for the occrisk collision-risk service."""

__version__ = "0.1.0"
