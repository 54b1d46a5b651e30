"""The version of chainsym (in the cache key, the manifests and every results folder)."""

__version__ = "0.1.0"
