"""Rendering and radiometry. ``bpy`` is imported only inside the render worker process."""
