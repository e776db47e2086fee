"""Bags: read, salvage, replay through the engine, write (the one output guard), recordings."""
