"""Shared test configuration. The helper modules (meshes, dataset_maker) live in
``tests/helpers/``, which pytest puts on the path (``pythonpath`` in pyproject.toml)."""
