"""Seeing a run: progress bars, animations, interactive HTML reports and a live 3-D view."""
