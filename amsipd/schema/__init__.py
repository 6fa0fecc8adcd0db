"""Configuration: the pydantic models of robots, scenes and the daemon, YAML loading, the network
rules and the telemetry's wire format, and check-config."""
