"""The operator's screen (``ductpaint hmi``): a web server that is a Zenoh client of the cell service."""
