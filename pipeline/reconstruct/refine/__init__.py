"""Refinement of the reconstructed mesh after stereo: :mod:`.shading` (multi-image photoclinometry)."""
