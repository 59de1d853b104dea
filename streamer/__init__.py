"""The online side: the deterministic cycle, interpolation along the path, the job, Zenoh, the CLI."""
