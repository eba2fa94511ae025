"""impactid: collision detection, isolation and identification for collaborative robots."""

__version__ = "0.2.0"
