"""The service: composition, control loop, frame loop, perception stage, reload, optimizer
workers and their shared memory, timing, real-time settings, systemd notify and telemetry."""
