"""SISPO Studio desktop application (PySide6). Qt is imported only inside the GUI modules."""
