"""Output files: py-pde FileStorage plus self-describing metadata."""

from .storage import mark_output, open_output, package_versions, read_output, stored_fields

__all__ = ["mark_output", "open_output", "package_versions", "read_output", "stored_fields"]
