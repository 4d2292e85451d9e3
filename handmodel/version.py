"""The package's version (one owner: ``pyproject.toml`` repeats it for the build)."""

__version__ = "0.1.0"
