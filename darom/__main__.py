"""``python -m darom ...`` entry point (see :mod:`darom.cli`)."""
from darom.cli import main

raise SystemExit(main())
