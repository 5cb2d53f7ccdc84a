"""``python -m occrisk``: the command line."""

from .cli import main

raise SystemExit(main())
