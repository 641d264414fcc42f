from gfc.version import __version__

__all__ = ["__version__"]
