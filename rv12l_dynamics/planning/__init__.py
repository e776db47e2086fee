"""Seam planning and the start-configuration advisor."""
