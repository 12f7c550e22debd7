"""The package version, in the ground floor so that writers stamp files without importing the package face."""

__version__ = "0.1.0"
