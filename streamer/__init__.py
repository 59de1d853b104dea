"""The real-time core: the deterministic cycle and everything it calls each cycle (clock, job, interpolation, gun).

It imports no Zenoh, no argparse, no rich and no matplotlib (import-linter checks it); the service
(``ductpaint.service``) runs it and talks to the world.
"""
