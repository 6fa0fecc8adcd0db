"""The subscriber commands: ``watch``, ``record`` and ``plot`` of a daemon's telemetry."""
