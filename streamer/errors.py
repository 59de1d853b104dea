"""The streamer's error family."""


class StreamerError(Exception):
    """Bad input to the streamer (a script, a command, a run folder) or a run that cannot start."""
