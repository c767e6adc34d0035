"""Plots and HTML/PDF reports (matplotlib, non-interactive backend)."""
