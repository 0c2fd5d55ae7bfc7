"""3D view and quick-look widgets. Qt lives only in ``viewer/*_widget.py``; this package never imports ``app``."""
