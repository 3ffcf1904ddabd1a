"""The package's version, in a module of its own: any module may read it without importing the package."""

__all__ = ["__version__"]

__version__ = "0.1.0"
