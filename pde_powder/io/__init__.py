"""Output files: py-pde FileStorage plus self-describing metadata, safe against hard kills."""

from .storage import (OutputLayoutError, PlaneData, PlaneOutput, ResumePoint, StoredPlane,
                      append_state, mark_output, open_output, output_layout, package_versions,
                      plane_output, read_output, read_planes, read_resume_point, stored_fields,
                      write_checkpoint)
from .killsafe import KillSafeStorage

__all__ = ["KillSafeStorage", "OutputLayoutError", "PlaneData", "PlaneOutput", "ResumePoint",
           "StoredPlane", "append_state", "mark_output", "open_output", "output_layout", "package_versions",
           "plane_output", "read_output", "read_planes", "read_resume_point", "stored_fields",
           "write_checkpoint"]
