"""Feedforward dynamics, seam planning and jump detection for 6-axis welding arms."""

from __future__ import annotations

__version__ = '0.1.0'
