"""The one place vitrail's version is written: read by setuptools (pyproject.toml),
``vitrail.__version__`` and the GIMP and Blender builds."""

__version__ = "0.1.0"
