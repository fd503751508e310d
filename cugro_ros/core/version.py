"""The package's version, here so that core reads it without importing the package root (`cugro_ros`
re-exports it); setup.py and package.xml spell the same number for the packaging tools."""

__version__ = "0.1.0"
