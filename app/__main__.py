"""`python -m app ...`: the kneetune command line."""

from app.cli import main

raise SystemExit(main())
