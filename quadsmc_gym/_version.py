"""The package version (one place; ``quadsmc_gym.__version__`` re-exports it)."""

__version__ = "0.1.0"
