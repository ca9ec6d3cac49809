"""Output files: py-pde FileStorage plus self-describing metadata."""

from .storage import open_output, package_versions, read_output

__all__ = ["open_output", "package_versions", "read_output"]
