"""``python -m fmap_hier``: the same as the ``fmap-hier`` command."""

from __future__ import annotations

from fmap_hier.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
