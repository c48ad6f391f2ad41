"""Launcher and CLI: starts the processes, watches their liveliness, runs jobs."""
