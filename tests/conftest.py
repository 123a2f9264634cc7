"""Shared test configuration: makes ``tests/meshes.py`` importable as ``meshes``."""
