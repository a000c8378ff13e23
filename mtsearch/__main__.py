"""python -m mtsearch: see mtsearch.cli."""

from mtsearch.cli import main

raise SystemExit(main())
