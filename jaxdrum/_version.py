"""The package version (its own module, so that the writers that record it need not import the package)."""

__version__ = "0.1.0"
