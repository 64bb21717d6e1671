"""GIMP side of the vitrail plug-in: arguments from the engine's schema, pixels in and out
of drawables, sites as a path.  Only these modules and the plug-in file import ``gi``."""
