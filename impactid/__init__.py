"""impactid: collision detection, isolation and identification for collaborative robots."""

__version__ = "0.2.0"


def __getattr__(name: str):  # type: ignore[no-untyped-def]
    """``impactid.Monitor`` (the streaming monitor), imported when first asked for: ``import impactid`` stays light."""
    if name in ("Monitor", "MonitorEvent"):
        from impactid.identification import monitor

        return getattr(monitor, name)
    raise AttributeError(f"module 'impactid' has no attribute {name!r}")
