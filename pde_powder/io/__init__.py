"""Output files: py-pde FileStorage plus self-describing metadata."""

from .storage import (OutputLayoutError, PlaneData, PlaneOutput, ResumePoint, StoredPlane,
                      append_state, mark_output, open_output, output_layout, package_versions,
                      plane_output, read_output, read_planes, read_resume_point, stored_fields,
                      write_checkpoint)

__all__ = ["OutputLayoutError", "PlaneData", "PlaneOutput", "ResumePoint", "StoredPlane",
           "append_state", "mark_output", "open_output", "output_layout", "package_versions",
           "plane_output", "read_output", "read_planes", "read_resume_point", "stored_fields",
           "write_checkpoint"]
