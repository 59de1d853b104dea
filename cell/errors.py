"""The error family of the cell configuration."""


class ConfigError(ValueError):
    """A cell or process configuration is wrong. The message names the file, the key path and the reason."""
