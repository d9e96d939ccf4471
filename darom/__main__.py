"""``python -m darom ...`` entry point (see :mod:`darom.cli`)."""
from darom.cli import main

if __name__ == "__main__":  # importing it (the API reference does) runs nothing
    raise SystemExit(main())
