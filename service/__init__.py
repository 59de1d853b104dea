"""The service: the Zenoh interface, operator commands, sd_notify, run records, the runner."""
