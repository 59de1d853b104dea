"""Device files (EDS) of the reference drive and the gun node that ship with ductpaint."""
