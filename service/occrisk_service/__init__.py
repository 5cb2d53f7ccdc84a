"""occrisk service: a numerical engine (``engine``) and its HTTP API (``api``)."""

__version__ = "0.1.0"
