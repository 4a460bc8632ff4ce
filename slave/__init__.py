"""slave package."""
