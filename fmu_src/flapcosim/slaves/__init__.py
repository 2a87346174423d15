"""pythonfmu slave classes and their build commands."""
