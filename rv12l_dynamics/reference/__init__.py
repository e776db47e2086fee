"""Reference implementations for tests and scripts (independent chain, Newton-Euler, Lagrange) and synthetic bags."""
