"""``python -m snapcnc`` is the ``snapcnc`` command (for shells where the script is not on PATH)."""
