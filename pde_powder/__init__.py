"""pde_powder: a py-pde based simulator of dense, compressible powder flow."""

__version__ = "0.1.0"
