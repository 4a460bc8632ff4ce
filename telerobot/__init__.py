"""telerobot package."""
